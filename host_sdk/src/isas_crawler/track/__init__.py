"""Ceiling-camera ground truth (the report's sec. 7.1) and its evaluation against a run log.

camera    the camera model: intrinsics with distortion, the table plane, the LED plane; checkerboard calibration
detect    the blue and red LEDs in a frame (white/grey excluded, weighted blob centroid), pixel → LED-plane metres
tracker   frames (image directory or video) → poses relative to the start → CSV t,x,y,theta
evaluate  a run log's estimated poses against that CSV: errors, table, plot
synth     a pinhole renderer with radial distortion (checkerboards, table frames with the LEDs) for the tests
See docs/track.md.
"""
from .camera import CalibrationError, CameraModel, calibrate_intrinsics, load_camera, save_camera, table_plane
from .detect import LedDetection, detect_led, detect_leds

__all__ = ["CalibrationError", "CameraModel", "LedDetection", "calibrate_intrinsics", "detect_led", "detect_leds",
           "load_camera", "save_camera", "table_plane"]
