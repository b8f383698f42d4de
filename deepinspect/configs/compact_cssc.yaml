# The compact (demo) model, stage 1: CSSC patches resized to its 64 px window, luminance only,
# augmented on the fly (scale jitter for distance errors, blur, contrast, brightness, noise).
# 560 iterations of 64 (~12 min wall on the shared 2-core machine); no FVGG teacher (none was trained).
arch: compact
optimizer: adam
lr: 2.0e-3
lr_steps: {400: 5.0e-4}
weight_decay: 1.0e-5
iterations: 560
batch_size: 64
checkpoint_every: 200
augment:
  crop_scale: [0.7, 1.0]
  blur_sigma_px: [0.3, 1.3]
