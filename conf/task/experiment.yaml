# Train and evaluate the variants of an experiment (use +experiment=NAME).
name: experiment
