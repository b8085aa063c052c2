# Fig. 8: set-point tracking through the stiffness, κ_eff = 3, 5, 1 for 100 s each at α = 1.25.
# Each entry is applied at sim time `t` through the designer's set_parameters service; an entry
# with `target_kappa_eff` is a stiffness request: the designer solves the speed of Fig. 7's intersection.
duration: 300.0
steps:
  - {t: 0.0, strategy: stiffness, alpha: 1.25, target_kappa_eff: 3.0}
  - {t: 100.0, target_kappa_eff: 5.0}
  - {t: 200.0, target_kappa_eff: 1.0}
