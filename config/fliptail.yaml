# Parameters of the fliptail stack, shared by every node (REP 103 units).
# μ_n = 0.5 N·s/m: the printed 0.2 is a misprint (see README, "How we read the paper").
/**:
  ros__parameters:
    use_sim_time: true
    # body (Section V.A)
    n: 5
    m_o: 0.04
    l_o: 0.05
    mu_n: 0.5
    mu_t: 0.01
    kappa: 5.0
    # design settings (designer; the controller's start-up gains)
    target_speed: 0.3
    target_kappa_eff: 0.0   # > 0: a stiffness request (κ_eff at alpha) instead of target_speed
    strategy: amplitude
    alpha: 1.25
    eta: 2.0
    method: exact
    kappa_min: 0.5
    kappa_max: 10.0
    alpha_max: 3.0
    # what the simulator allows and how it samples the law: the simulator's own settings, and the designer's
    # limits (it refuses a design whose predicted gait leaves them)
    control_period: 0.005
    plant_step: 0.005     # one RK4 step per period: same speed as 1 ms to 1e-8 m/s
    torque_limit: 0.5     # N·m per joint; the default design peaks at 0.051
    theta_max: 6.283185307179586   # envelope: |θ_i| ≤ 2π rad
    dtheta_max: 200.0     # envelope: |θ'_i| rad/s
    speed_max: 10.0       # envelope: |v| m/s

/fliptail/simulator:
  ros__parameters:
    use_sim_time: false   # the simulator is the clock
    mode: lockstep
    clock_period: 0.02    # /clock every 20 ms of sim time
    seed: 0
    command_timeout: 0.5           # realtime: sim s the last command is held, then zero torque
    lockstep_command_timeout: 2.0  # lockstep: wall s without an answer, then zero torque (a dead controller)

/fliptail/designer:
  ros__parameters:
    # The designer keeps no time of its own (it answers requests), so it does not follow /clock: on sim
    # time its executor would wake for every /clock message.
    use_sim_time: false

/fliptail/controller:
  ros__parameters:
    # entrainment: law (12). tracking: the paper's "standard method", the design's natural oscillation as a fixed
    # periodic command tracked by computed-torque PD feedback (theory/tracking.py); fliptail up --controller tracking
    law: entrainment
    tracking_bandwidth: 4.0   # tracking: error bandwidth ω_c = 4 × the gait frequency, critically damped on the model
    command_limit: 0.5        # the motors' |τ_i| limit, N·m: a larger torque of the law is scaled down whole
