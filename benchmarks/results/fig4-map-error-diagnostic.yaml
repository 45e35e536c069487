format: pipeloc-sweep/1
name: fig4-map-error-diagnostic
seed: 0
trajectories: 40
steps: 1000
filters: [hybrid, continuous]
particles: [100, 400]
init: known
threshold_m: 25
panels:
  - name: "section V overrides, no distortion"
    conditions:
      - {map.dx_M: 0.000001}
  - name: "section V overrides but the gyro turn kernel"
    set: {filters.map_error.turn_weight: gyro, filters.map_error.sigma_rho: "2 * sigma_theta"}
    conditions:
      - {map.dx_M: 0.000001}
      - {map.dx_M: 5.0}
      - {map.dx_M: 10.0}
