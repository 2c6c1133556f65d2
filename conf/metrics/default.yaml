# Metric plugins run by task=eval (CONVENTIONS section 6); override e.g. metrics.lpips.weights=PATH.
defaults:
  - /metric@map_rmse: map_rmse
  - /metric@render_rmse: render_rmse
  - /metric@lpips: lpips
  - _self_

lpips:
  n_views: ${metrics.render_rmse.n_views}
  seed: ${metrics.render_rmse.seed}
