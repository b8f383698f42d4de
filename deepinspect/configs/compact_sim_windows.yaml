# The compact (demo) model, stage 3: the stage-2 model fine-tuned on the detector's own windows of
# simulated logs (`bridgescan dataset from-sim --windows`: posed views of world seeds 1-4 and 6-13,
# every 4th frame at full and half camera resolution, 5% of the no_defect windows), half of each batch
# plain concrete / background (they are ~95% of a flight's windows), a quarter each crack and spalling.
# Train on the CSSC manifest and the window set together (--data twice; the CSSC patches keep the
# real-data accuracy), --init-from the stage-2 model. 5-15 min on 2 cores (bench/deepinspect.py).
arch: compact
optimizer: adam
lr: 1.0e-3
lr_steps: {4200: 3.0e-4}
weight_decay: 1.0e-5
iterations: 6000
batch_size: 64
checkpoint_every: 1000
class_shares: {no_defect: 0.5, crack: 0.25, spalling: 0.25}
augment:
  rot90_p: 0.5
  crop_scale: [0.85, 1.0]
  blur_sigma_px: [0.3, 1.3]
