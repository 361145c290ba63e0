# As circle_pole_100g.yaml, but the controller is designed on the thesis's massless pole and flown
# on the 0.1 kg uniform rod (the hover feed-forward then misses the pole's weight).
name: circle_pole_100g_light_design
reference: {kind: circle}
plant:
  pole_mass: 0.1          # kg
  pole_kind: uniform_rod
design_plant:
  pole_mass: 0.0
