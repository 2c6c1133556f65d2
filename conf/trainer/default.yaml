# Passed to lightning.Trainer as keyword arguments (any Trainer option works here).
accelerator: auto
devices: 1
max_steps: ${train.max_steps}
val_check_interval: ${train.val_every}
check_val_every_n_epoch: null
log_every_n_steps: 10
enable_progress_bar: true
precision: 32-true
deterministic: false
