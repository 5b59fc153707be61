"""Vision algorithms (the paper's vision module): calibration, YUV segmentation, tracking, scene, classes.

Modules: segmentation (chroma-sector colour models, blobs), tracker (per-camera blob tracking), stereo
(pinhole cameras, triangulation), calibration (checkerboard stereo calibration), observe (per stereo
frame 3-D observations), scene (the configuration structure: bridge, object, targets), classify (grip,
transport, goal, colour with confidences). Errors: services.vision.errors (VisionError and below).
"""
