# No relation map (the paper's "w/o RE" ablation); K_L and the mask are still computed.
name: none
kl: centre
window: 1
threshold: 0.95
