"""curiosity: PPO driven by forward-dynamics curiosity (Burda et al., 'Large-Scale Study of Curiosity-Driven Learning')."""
