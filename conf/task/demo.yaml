# The default job: render a procedural material's near/far capture (no downloads).
name: demo
