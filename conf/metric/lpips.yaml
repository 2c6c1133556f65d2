# LPIPS (AlexNet) on the re-renderings; null when no AlexNet weights are available offline.
name: lpips
weights: null  # alexnet-owt-7be5be79.pth (null: the torch hub cache)
n_views: 30  # the same configurations as render_rmse
seed: 0
