# Re-rendering RMSE over seeded random light/view configurations.
name: render_rmse
n_views: 30  # configurations per material (the protocol's 30)
seed: 0
