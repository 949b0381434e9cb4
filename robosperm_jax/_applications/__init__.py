"""The applications built on the entry points: batched sweeps (`sweep`), design
optimisation (`design`) and calibration to measured speeds (`calibrate`)."""
