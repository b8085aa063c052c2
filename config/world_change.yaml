# The paper's "gait adaptation to changing environment": at t = 60 s the water's normal drag falls to 0.6 × (μ_n
# 0.5 → 0.3 N·s/m). Each step is applied at its sim time; a `world:` step sets the simulator's world parameters
# (m_o, mu_n, mu_t, kappa), which the designer and the controller do not know: with --identify and --speed-loop the
# designer identifies the new world and the loop re-settles (issue 18).
duration: 120.0
steps:
  - {t: 60.0, world: {mu_n: 0.3}}
