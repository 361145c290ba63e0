"""The error every config problem becomes, and how values are shown in its lines."""

from __future__ import annotations


class ConfigError(Exception):
    """A config that cannot be used; ``problems`` holds one line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


MAX_SHOWN = 80  # characters of a value echoed in a message
MAX_SHOWN_SET = 200  # characters of a --set item (key path and value) echoed in a message


def clip(text: str, limit: int = MAX_SHOWN) -> str:
    """``text`` cut to ``limit`` characters (an ellipsis and the full length say it was cut)."""
    return text if len(text) <= limit else f"{text[:limit - 1]}... ({len(text)} characters)"


def one_line(exc: Exception) -> str:
    """An exception's message on one line."""
    return " ".join(str(exc).split())
