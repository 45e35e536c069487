# pipeloc scenario: the paper's defaults (Worley & Anderson, ECMR 2021).
# robot: Table I; filters: Table II, matched to the robot's noise (docs/decisions.md D17, D18), with the
# section V overrides under map distortion. Every key is described in docs/scenarios.md. Units: metres and
# radians. A filter value may be a number, "SYMBOL" or "FACTOR * SYMBOL", where SYMBOL is a key of the
# robot section (dx, sigma_x, sigma_theta, u_x, ...).
format: pipeloc-scenario/1
seed: 0                       # default seed; --seed overrides
steps: 1000                   # time steps per trajectory (section V: 1000 steps, about 4.5 km)
start: random                 # or {link: "<link id in the map>", x: 12.5, d: 1} (x metres from the link's start)
noise_reading: std            # "std": sigma_x*dx, sigma_theta*|dtheta|, sigma_psi*dx are standard deviations (D1); "variance": variances
threshold: 25.0               # error threshold (m): of the error rate (section V), and the radius of the filters' confidence

robot:                        # Table I
  dx: 5.0                     # Δx, commanded step, odometry when not stopped at a node (m), eq. 3
  motion_noise: gaussian      # "gaussian": eq. 3 with v_t ~ N(0, sigma_x*dx); "uniform": integrated uniform noise, eq. 4
  sigma_x: 0.2                # σ_x, eq. 3 motion noise: std sigma_x*dx (m/m)
  u_x: 1.0                    # u_x, eq. 4: v~_t uniform in [-u_x, u_x] (m)
  k_v: 0.8                    # k_v, eq. 4: v_t = k_v v_{t-1} + (1 - k_v) v~_t, in [0, 1)
  sigma_theta: 0.1            # σ_θ, eq. 5 angular noise: std sigma_theta*|dtheta| (rad/rad)
  beta_p: 0.0                 # β_p, false-positive rate of node detection z (II-C), in [0, 1]
  beta_n: 0.0                 # β_n, false-negative rate of node detection z (II-C), in [0, 1]

map:
  dx_M: 0.0                   # Δx_M, eq. 29 map distortion magnitude (m)
  k_M: 0.01                   # k_M, eq. 29 spatial frequency of the distortion (1/m)

filters:                      # Table II
  hybrid:                     # section IV, "1D"
    particles: 100            # M
    motion: auto              # eq. 18 noise: "auto" as the robot moves (eq. 3: Gaussian; eq. 4: a drift per particle), "gaussian", "drift"
    sigma_psi: matched        # σ_ψ, eq. 18 Gaussian noise per metre: "matched" is 1.2 σ_x (Table II), or eq. 4's long-run std x 1.2 (D17)
    u_psi: 1.2 * u_x          # the filter's eq. 4 drift, u (m), under drift motion
    k_psi: k_v                # the filter's eq. 4 drift, k
    sigma_n: dx               # σ_n, eq. 19 node transition std (m)
    turn_weight: gyro         # eq. 23 kernel std: "gyro" (sigma_rho*|dtheta| read as D1, plus sigma_rho_min; D18) or "fixed" (sigma_rho)
    sigma_rho: 2 * sigma_theta  # σ_ρ, eq. 23: per radian turned (gyro), or the std itself (fixed; Table II's 1D "σ_ω" = 10 σ_θ, D3)
    sigma_rho_min: 0.05       # eq. 23 kernel std floor under turn_weight: gyro (rad)
    sigma_g: 5 * dx           # σ_g, eq. 27 kernel std (m); Table II's "5x m" read as 5 Δx (D4)
    epsilon_alpha: 0.1        # ε_α, eq. 20-21 weight floor
    mixture: true             # section IV-B mixture distribution sampling (eq. 24-28)
    mixture_weight: 1.0       # scale of the proposals' weights against the predicted set's (1: combined as they are)
    mixture_when: always      # "always": proposals at every detection (the paper); "lost": only while the lost detector fires
    resample: always          # "always" (the paper), or "ess": only when the effective sample size falls below ess_threshold M
    ess_threshold: 0.5
    adaptive: "off"           # "off": M particles; "kld": KLD sampling (Fox 2003) between particles_min and particles_max
    particles_min: 50
    particles_max: 2000
    kld_epsilon: 0.05
    kld_delta: 0.01
    recovery: "off"           # "off", or "inject": when lost (the likelihood's w_fast < recovery_ratio w_slow), inject particles
    recovery_slow: 0.01       #   where the recent detections are likely (docs/algorithms.md); AMCL's alpha_slow, alpha_fast
    recovery_fast: 0.3
    recovery_ratio: 0.5
    recovery_confidence: 0.3  #   lost, too, while the confidence of the estimate is below this
    recovery_max: 0.3         #   the largest share of the particles injected at one detection
  continuous:                 # section III, "2D"
    particles: 100            # M
    motion: auto              # eq. 14 noise, as for the hybrid filter
    sigma_psi: matched        # σ_ψ, eq. 14 Gaussian noise per metre (D17)
    u_psi: 1.2 * u_x          # the filter's eq. 4 drift, u (m), under drift motion
    k_psi: k_v                # the filter's eq. 4 drift, k
    sigma_omega: 1.2 * sigma_theta  # σ_ω, eq. 14 angular noise per radian turned (the gyro's eq. 5 model x 1.2)
    sigma_omega_min: 0.1      # σ_ω,min, eq. 14 angular noise floor of every step (rad; squared under the variance reading)
    sigma_l: dx               # σ_l, eq. 16 link measurement std, distance to the nearest link when z = L (m) (D2)
    sigma_n: dx               # σ_n, eq. 16 node measurement std, distance to the nearest node when z = N (m) (D2)
  grid:                       # the exact filter of the hybrid filter's model (docs/algorithms.md); its model is filters.hybrid's
    cell: 1.0                 # h, cell length (m)
    prune: 1.0e-9             # states below this share of the total mass are dropped (the bound: docs/algorithms.md)
  map_error:                  # section V: replaces the keys above, in whichever filter has them, when map.dx_M > 0
    sigma_psi: 0.4
    sigma_omega: 0.2
    sigma_l: 10
    sigma_n: 10
    turn_weight: fixed
    sigma_rho: 2.5
