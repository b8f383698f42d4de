"""Command modules; each defines `register(app)` adding its commands to the typer app."""

COMMAND_MODULES = (
    "sim_cmds",  # simulate
    "flight_cmds",  # plan, fly
    "vio_cmds",  # vio, eval-traj
    "slam_cmds",  # slam, vocab
    "deepinspect_cmds",  # dataset ..., train, evaluate, detect
    "calibrate_cmds",  # calibrate ...
    "registration_cmds",  # register, review, report
    "pipeline_cmds",  # process, config
    "demo_cmds",  # demo
)
