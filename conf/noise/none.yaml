# Ideal captures, no hand-held noise.
name: none
