# SimWindowsConfig of the stage-4 window set: as stage 3's (every 4th frame, full and half camera
# resolution, 5% of the plain windows at random), plus a quarter of the plain windows the model
# given by --hard-negatives calls crack or spalling with p >= 0.3 (its thresholds are 0.35 / 0.55).
frame_step: 4
negative_fraction: 0.05
hard_negative_min_p: 0.3
hard_negative_fraction: 0.25
