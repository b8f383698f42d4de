# The compact (demo) model, stage 2: fine-tuned on CSSC + simulated field patches (dataset from-sim),
# starting from stage 1 (pass --init-from).
arch: compact
optimizer: adam
lr: 1.0e-3
lr_steps: {210: 3.0e-4}
weight_decay: 1.0e-5
iterations: 300
batch_size: 64
checkpoint_every: 100
augment:
  crop_scale: [0.7, 1.0]
  blur_sigma_px: [0.3, 1.3]
