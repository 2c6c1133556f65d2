# No test-time refinement: the network's estimate as it is.
name: none
