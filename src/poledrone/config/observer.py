"""The ``observer`` section: the Luenberger observer of the pole and its four poles.

A pole is a number or a ``[re, im]`` pair; the poles must be stable, come in conjugate
pairs and repeat at most twice (two measurements, a and b).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Discriminator, Field, Tag, field_validator

from .base import Finite, Pair, Strict

Pole = Annotated[
    Union[Annotated[Finite, Tag("real")], Annotated[Pair, Tag("complex")]],
    Discriminator(lambda v: "complex" if isinstance(v, (list, tuple)) else "real"),
]


class ObserverConfig(Strict):
    """Luenberger observer of the pole (thesis 4.3): four poles of A_p + H C_p."""

    poles: list[Pole] = Field(min_length=4, max_length=4)
    initial_estimate: dict[Literal["a", "va", "b", "vb"], Finite] = Field(default_factory=dict)

    @field_validator("poles")
    @classmethod
    def _check_poles(cls, poles: list[Any]) -> list[Any]:
        values = [_as_complex(p) for p in poles]
        for v in values:
            if sum(abs(w - v) <= 1e-12 * max(1.0, abs(v)) for w in values) > 2:
                raise ValueError(f"pole {_fmt_complex(v)} is repeated more than twice: with two measurements "
                                 "(a, b) a pole can be placed at most twice")
            if v.real >= 0:
                raise ValueError(f"every observer pole needs a negative real part (got {_fmt_complex(v)})")
        unmatched = [v for v in values if v.imag != 0]
        for v in list(unmatched):
            if v in unmatched:
                unmatched.remove(v)
                if v.conjugate() in unmatched:
                    unmatched.remove(v.conjugate())
                else:
                    raise ValueError(f"complex pole {_fmt_complex(v)} has no conjugate partner")
        return poles

    def pole_values(self) -> tuple[complex, ...]:
        """The requested poles as complex numbers, in config order."""
        return tuple(_as_complex(p) for p in self.poles)


def _as_complex(p: Any) -> complex:
    return complex(p[0], p[1]) if isinstance(p, tuple) else complex(p)


def _fmt_complex(v: complex) -> str:
    return f"{v.real:g}" if v.imag == 0 else f"[{v.real:g}, {v.imag:g}]"
