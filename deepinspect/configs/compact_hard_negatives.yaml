# The compact (demo) model, stage 4: the stage-3 model fine-tuned once more on a window set that
# also holds its hard negatives (`bridgescan dataset from-sim --windows --hard-negatives STAGE3`
# with configs/sim_windows_hard.yaml: the plain windows stage 3 still calls a defect, a quarter of
# them: form-tie holes, stains, element edges, shadows), on the posed views of the training worlds
# and a flight over one of them. Train on the CSSC manifest and that set together (--data twice),
# --init-from the stage-3 model, at stage 3's final learning rate.
arch: compact
optimizer: adam
lr: 3.0e-4
lr_steps: {2000: 1.0e-4}
weight_decay: 1.0e-5
iterations: 3000
batch_size: 64
checkpoint_every: 1000
class_shares: {no_defect: 0.5, crack: 0.25, spalling: 0.25}
augment:
  rot90_p: 0.5
  crop_scale: [0.85, 1.0]
  blur_sigma_px: [0.3, 1.3]
