format: pipeloc-sweep/1
name: fig4-pilot-std
seed: 0
trajectories: 6
steps: 1000
filters: [hybrid, continuous]
particles: [100, 400]
init: known
threshold_m: 25
panels:
  - name: "(a) sigma_x"
    conditions:
      - {robot.sigma_x: 0.3}
      - {robot.sigma_x: 0.5}
      - {robot.sigma_x: 0.7}
      - {robot.sigma_x: 1.0}
      - {robot.sigma_x: 2.0}
  - name: "(b) sigma_theta"
    conditions:
      - {robot.sigma_theta: 0.2}
      - {robot.sigma_theta: 0.4}
      - {robot.sigma_theta: 0.8}
      - {robot.sigma_theta: 1.6}
      - {robot.sigma_theta: 3.2}
  - name: "(c) u_x"
    set: {robot.motion_noise: uniform}
    conditions:
      - {robot.u_x: 2.0}
      - {robot.u_x: 4.0}
      - {robot.u_x: 6.0}
      - {robot.u_x: 8.0}
      - {robot.u_x: 12.0}
      - {robot.u_x: 16.0}
  - name: "(d) beta"
    conditions:
      - {robot.beta_p: 0.01, robot.beta_n: 0.01}
      - {robot.beta_p: 0.02, robot.beta_n: 0.02}
      - {robot.beta_p: 0.05, robot.beta_n: 0.05}
      - {robot.beta_p: 0.1, robot.beta_n: 0.1}
      - {robot.beta_p: 0.2, robot.beta_n: 0.2}
  - name: "(e) dx_M"
    conditions:
      - {map.dx_M: 2.0}
      - {map.dx_M: 5.0}
      - {map.dx_M: 10.0}
      - {map.dx_M: 20.0}
