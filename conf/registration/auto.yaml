# Try registration methods in order; the first success wins (details.tried says why others failed).
# The chain's members are the methods' own configs (conf/registration/NAME.yaml), so
# registration.chain.sift.ratio=0.8 reaches auto's sift; ~registration.chain.markers drops one.
defaults:
  - /registration@chain.sift: sift
  - /registration@chain.markers: markers
  - /registration@chain.corner_box: corner_box
  - _self_
name: auto
identity_first: true  # a same-size pair is first tested as it is (pre-aligned: kept)
identity_min_correlation: 0.25  # gradient correlation a kept identity needs
identity_max_offset_px: 1.0  # residual shift (px) a kept identity may have
