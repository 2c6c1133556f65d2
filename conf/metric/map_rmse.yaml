# Per-map RMSE (N, D, R, S) in [0, 1] space.
name: map_rmse
