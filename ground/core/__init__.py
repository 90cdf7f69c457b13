"""Pure math of the ground station, no I/O: frames and sign conventions, the camera
model, pose from marker pixels, Double Exponential Smoothing, the UAV servo law."""
