# A world whose tangential drag is three times the model's (μ_t 0.03 instead of 0.01): the default design swims
# a quarter slow in it (0.226 m/s for 0.3). fliptail up --world config/world_mu_t_x3.yaml [--speed-loop]
mu_t: 0.03
