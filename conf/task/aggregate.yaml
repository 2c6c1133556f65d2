# Collect the runs of a sweep folder (input.sweep=DIR) into one table and a relative-RMSE plot.
name: aggregate
