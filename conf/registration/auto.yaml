# Try registration methods in order; the first success wins (details.tried says why others failed).
name: auto
chain: [sift, markers, corner_box]  # plugin names or {name: ..., param: ...} mappings
identity_first: true  # a same-size pair is first tested as it is (pre-aligned: kept)
identity_min_correlation: 0.25  # gradient correlation a kept identity needs
identity_max_offset_px: 1.0  # residual shift (px) a kept identity may have
