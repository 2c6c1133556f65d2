# Register a far photo onto a near photo: python -m nfp task=register input.near=A input.far=B
name: register
