# Render near/far captures, relation map and preview of input.maps (or a procedural material).
name: render
