# Try registration methods in order; the first success wins (details.tried says why others failed).
name: auto
chain: [sift, markers, corner_box]  # plugin names or {name: ..., param: ...} mappings
