"""nfp: near/far flash-pair SVBRDF capture, an open implementation of NFPLight."""

__version__ = "0.1.0"
