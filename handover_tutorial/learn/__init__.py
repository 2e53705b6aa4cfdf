"""Part III: GP latent reward, contextual policy, C-REPS and the learning loop. Arrays only: no simulator."""
