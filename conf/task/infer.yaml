# Photos -> maps: python -m nfp task=infer input.near=A input.far=B [checkpoint=BUNDLE]
#                 python -m nfp task=infer input.dir=DIR   (one sub-folder per near/far pair)
name: infer
