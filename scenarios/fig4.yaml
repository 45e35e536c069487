# pipeloc sweep: the experiment of the paper's Fig. 4 (Worley & Anderson, ECMR 2021, section V).
#
#   pipeloc sweep scenarios/fig4.yaml -o fig4/                               # the full grid
#   pipeloc sweep scenarios/fig4.yaml -o quick/ --trajectories 2 --steps 100 # a smoke test (CI)
#   pipeloc plot fig4/ -o fig4.png
#
# Five sources of uncertainty, three magnitudes each: the Table I value first,
# then two larger ones. The paper does not print its magnitudes; these were
# chosen by pilot sweeps under the current defaults (benchmarks/results/fig4-pilot-std.yaml)
# to span "both filters work" to "both fail" on the L-Town map (docs/results.md,
# "Fig. 4 reproduction", says why each). scenarios/fig4-earlier.yaml has the
# magnitudes chosen under the variance reading, for the earlier figures.
# Conditions are scenario overrides over the base scenario (Tables I and II);
# the section V filter overrides (filters.map_error) apply by themselves
# whenever map.dx_M > 0. Described key by key in docs/sweeps.md.
format: pipeloc-sweep/1
name: fig4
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
  - name: "(a) Gaussian motion noise"         # eq. 3: std sigma_x*dx per step (D1)
    conditions:
      - {robot.sigma_x: 0.2}                  # Table I
      - {robot.sigma_x: 0.7}
      - {robot.sigma_x: 2.0}
  - name: "(b) angular measurement noise"     # eq. 5: std sigma_theta*|dtheta| (D1)
    conditions:
      - {robot.sigma_theta: 0.1}              # Table I
      - {robot.sigma_theta: 0.4}
      - {robot.sigma_theta: 1.6}
  - name: "(c) integrated uniform motion noise"  # eq. 4, k_v = 0.8
    set: {robot.motion_noise: uniform}
    conditions:
      - {robot.u_x: 1.0}                      # Table I
      - {robot.u_x: 6.0}
      - {robot.u_x: 12.0}
  - name: "(d) false detection rates"         # II-C, beta_p = beta_n
    conditions:
      - {robot.beta_p: 0.0, robot.beta_n: 0.0}    # Table I
      - {robot.beta_p: 0.05, robot.beta_n: 0.05}
      - {robot.beta_p: 0.1, robot.beta_n: 0.1}
  - name: "(e) map distortion"                # eq. 29, k_M = 0.01; section V filter overrides when > 0
    conditions:
      - {map.dx_M: 0.0}                       # Table I
      - {map.dx_M: 5.0}
      - {map.dx_M: 10.0}
