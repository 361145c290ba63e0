# The thesis circle with a 0.1 kg pole: a uniform rod of 1 m on the drone's centre of mass (the
# thesis's 2D pole, in 3D), whose reaction the drone now feels.  The controller is designed on the
# same (coupled) model; add design_plant: {pole_mass: 0.0} to design on the thesis's light pole.
name: circle_pole_100g
reference: {kind: circle}
plant:
  pole_mass: 0.1          # kg
  pole_kind: uniform_rod
