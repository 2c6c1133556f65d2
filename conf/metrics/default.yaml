# Metric plugins run by task=eval, each with its parameters (CONVENTIONS section 6).
map_rmse: {}
render_rmse:
  n_views: 30  # seeded light/view configurations per material
  seed: 0
lpips:
  weights: null  # AlexNet weights file (null: the torch hub cache)
  n_views: ${metrics.render_rmse.n_views}
  seed: ${metrics.render_rmse.seed}
