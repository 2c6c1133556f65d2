# glTF 2.0 export: a textured quad, metallic-roughness + KHR_materials_specular (plugins/exporter/gltf.py).
name: gltf
title: null  # the material's name in the file; null = the output folder's name
size: 2.0  # side length of the quad in glTF units (metres); 2.0 keeps the sample's [-1, 1] square
