# Capture planning: python -m nfp task=plan camera.fov=79 camera.sample_cm=10 [capture=real]
name: plan
