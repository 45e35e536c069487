# pipeloc sweep: Fig. 4 with the magnitudes chosen under the variance reading (the earlier defaults).
#
# docs/results.md, "Under the earlier defaults", measured with these magnitudes and Table II's
# parameters as printed (docs/scenarios.md, "Table II as printed"), under each noise reading:
#
#   pipeloc sweep scenarios/fig4-earlier.yaml -o fig4/ --set noise_reading=variance OVERRIDES
#   pipeloc sweep scenarios/fig4-earlier.yaml -o fig4-std/ --set noise_reading=std OVERRIDES
#
# where OVERRIDES are the --set options of docs/scenarios.md, "Table II as printed", but its noise_reading.
#
# scenarios/fig4.yaml is the experiment under the current defaults.
#
# Five sources of uncertainty, three magnitudes each: the Table I value first,
# then two larger ones. The paper does not print its magnitudes; these were
# chosen by pilot sweeps to span "both filters work" to "both fail" on the
# L-Town map (docs/results.md, "Fig. 4 reproduction", says why each).
# Conditions are scenario overrides over the base scenario (Tables I and II);
# the section V filter overrides (filters.map_error) apply by themselves
# whenever map.dx_M > 0. Described key by key in docs/sweeps.md.
format: pipeloc-sweep/1
name: fig4-earlier
# scenario: default.yaml      # base scenario, relative to this file (default: the bundled Tables I and II)
# map: ../maps/l-town.map     # relative to this file (default: the bundled L-Town map)
seed: 0
trajectories: 100             # per condition (section V)
steps: 1000                   # per trajectory, about 4.5 km
filters: [hybrid, continuous] # red 1D, blue 2D
particles: [100, 200, 400]
init: known                   # the filters start from the robot's true start pose
threshold_m: 25               # error rate: share of steps with error > 25 m

panels:
  - name: "(a) Gaussian motion noise"         # eq. 3, variance sigma_x*dx per step
    conditions:
      - {robot.sigma_x: 0.2}                  # Table I
      - {robot.sigma_x: 1.0}
      - {robot.sigma_x: 4.0}
  - name: "(b) angular measurement noise"     # eq. 5, variance sigma_theta*|dtheta|
    conditions:
      - {robot.sigma_theta: 0.1}              # Table I
      - {robot.sigma_theta: 0.4}
      - {robot.sigma_theta: 1.6}
  - name: "(c) integrated uniform motion noise"  # eq. 4, k_v = 0.8
    set: {robot.motion_noise: uniform}
    conditions:
      - {robot.u_x: 1.0}                      # Table I
      - {robot.u_x: 4.0}
      - {robot.u_x: 8.0}
  - name: "(d) false detection rates"         # II-C, beta_p = beta_n
    conditions:
      - {robot.beta_p: 0.0, robot.beta_n: 0.0}    # Table I
      - {robot.beta_p: 0.02, robot.beta_n: 0.02}
      - {robot.beta_p: 0.1, robot.beta_n: 0.1}
  - name: "(e) map distortion"                # eq. 29, k_M = 0.01; section V filter overrides when > 0
    conditions:
      - {map.dx_M: 0.0}                       # Table I
      - {map.dx_M: 5.0}
      - {map.dx_M: 10.0}
