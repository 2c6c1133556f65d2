# Benchmark suite: python -m nfp task=bench hydra.run.dir=OUT -> bench.json, bench.md.
# Any section below may set its own repeats / warmup (null: the global values).
name: bench
sections: [inference, tiled, renderer, training, optim, refine, registration, matmul]  # run in this order
repeats: 5  # timed runs per figure; the median is reported
warmup: 1  # untimed runs before them (first-call allocations, thread pools)
child_timeout_s: 3600  # limit for one fresh-process configuration (inference, tiled)
overrides: []  # extra config overrides of the benchmarked models, e.g. [predictor=single_branch]
inference:  # end-to-end estimate() (tile, overlap: infer.tile, infer.overlap)
  sizes: [256, 512, 1024, 2048]  # model=small, px per side
  paper_sizes: [256, 512, 1024]  # model=paper: slow on a CPU (2048 px takes minutes a run)
  repeats: 3  # fewer runs: the large sizes take seconds to minutes each
  warmup: 1  # untimed runs per configuration
tiled:  # tiled model=small inference; s/Mpx against the smallest size
  sizes: [1024, 2048, 4096]  # px per side
  repeats: 3  # timed runs per size
  warmup: 1  # untimed runs per size
renderer:  # capture_pair throughput, without and with gradients
  sizes: [256, 1024]  # px per side
training:  # data preparation and training_step + backward + optimiser step, model=small
  stages: [denoiser, predictor, joint]  # the stages timed
  batch: 8  # samples per step
  resolution: 64  # crop size, px
  sample_size: 256  # crops are windows of samples this wide (the training recipe's)
  bank: 64  # materials of the bank measured against per-sample generation (0: no bank)
optim:  # the optim baseline's time per material vs model=small's estimate
  resolution: 256  # px per side
  iterations: null  # null: the plugin's default
  repeats: 1  # one run: it takes about 40 s
  warmup: 0  # no untimed run
refine:  # seconds per material of each refiner after the shipped model's estimate
  resolution: 256  # px per side
  refiners: [maps, network, scales]  # conf/refiner/NAME.yaml, as configured there
  repeats: 1  # one run: each takes up to its time_s
  warmup: 0  # no untimed run
registration:  # seconds per registration on synthetic phone pairs
  plugins: [sift, markers, corner_box, loftr]  # unregistered ones (or loftr without weights) are skipped
  sizes: [[1024, 768], [4032, 3024]]  # near photo [width, height]
matmul:  # float32 matmul throughput and the fraction each network achieves
  size: 2048  # torch.mm of size x size
  resolution: 256  # network inputs, px per side (MACs and forward time)
targets:  # performance targets, evaluated and reported (not asserted)
  latency_size: 256  # px of the latency and speed-up targets
  latency_s: 0.5  # model=small end to end below this many seconds
  tiled_size: 4096  # px of the memory target (must be in tiled.sizes)
  tiled_peak_gb: 4.0  # peak resident memory below this many GB (10^9 bytes)
  linear_pct: 10.0  # tiled s/Mpx within this many % of the smallest size's
  speedup: 10.0  # model=small at least this many times faster than model=paper
  refine_s: 20.0  # each refiner at most this many seconds per material (refine.resolution)
