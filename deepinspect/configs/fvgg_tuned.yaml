# FVGG recipe to compare with the paper's schedule (the default, SGD 1e-3 x 400 iterations of 40):
# Adam at 1e-4 for 1200 iterations, meant to fit the randomly initialised fc6-fc8 of an HED-initialised
# VGG-16 better. NOT yet measured: at ~6-12 s per iteration on the shared 2-core machine it did not fit
# the session that wrote it. Run: bridgescan train --data cssc.csv --config deepinspect/configs/fvgg_tuned.yaml
optimizer: adam
lr: 1.0e-4
lr_steps: {900: 3.0e-5}
weight_decay: 0.0
iterations: 1200
batch_size: 40
cache_variants: 2
augmented_fraction: 0.5
