"""Finding the crawler's LEDs in a ceiling-camera frame (BGR, as OpenCV reads it).

As in 2017 (report sec. 7.1): the blue LED is where blue is at its maximum, white and grey regions excluded (the
table is white: R ≈ G ≈ B there, within `grey_tolerance`); the LED's blob is the connected region around that
maximum whose colour score stays above `threshold`, and its position is the score-weighted centroid of the blob.
The red LED is found the same way with the red score. The score of a colour is how far that channel stands above
the larger of the other two. No blob (or a blob of fewer than `min_pixels`) is a gap, not an error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COLOURS = {"blue": 0, "red": 2}   # channel index in BGR


@dataclass(frozen=True)
class LedDetection:
    colour: str
    pixel: tuple[float, float]   # (u, v) weighted centroid, distorted pixel coordinates
    pixels: int                  # blob size
    peak: float                  # the maximum colour score in the blob


@dataclass(frozen=True)
class DetectorSettings:
    threshold: float = 40.0       # colour score (0-255) a pixel needs to belong to an LED blob
    grey_tolerance: float = 25.0  # max(R, G, B) - min(R, G, B) at or below this is white/grey, never an LED
    min_pixels: int = 3           # smaller blobs are noise: a gap
    max_pixels: int = 5000        # larger blobs are not an LED (a coloured object): a gap


def colour_score(frame: np.ndarray, colour: str, settings: DetectorSettings = DetectorSettings()) -> np.ndarray:
    """Per pixel: channel minus the larger other channel, 0 in white/grey regions and below zero."""
    if frame.ndim != 3 or frame.shape[2] < 3:
        raise ValueError(f"a colour frame (H, W, 3) is needed, got shape {frame.shape}")
    f = frame[..., :3].astype(np.int16)
    c = COLOURS[colour]
    others = [i for i in range(3) if i != c]
    score = f[..., c] - np.maximum(f[..., others[0]], f[..., others[1]])
    spread = f.max(axis=2) - f.min(axis=2)
    score[spread <= settings.grey_tolerance] = 0
    return np.clip(score, 0, None).astype(np.float32)


def detect_led(frame: np.ndarray, colour: str = "blue",
               settings: DetectorSettings = DetectorSettings()) -> LedDetection | None:
    """The LED of that colour in the frame, or None (a gap)."""
    import cv2
    score = colour_score(frame, colour, settings)
    peak_idx = int(np.argmax(score))
    peak = float(score.flat[peak_idx])
    if peak <= settings.threshold:
        return None
    mask = (score > settings.threshold).astype(np.uint8)
    _n, labels = cv2.connectedComponents(mask, connectivity=8)
    label = labels.flat[peak_idx]
    vs, us = np.nonzero(labels == label)
    if not (settings.min_pixels <= len(us) <= settings.max_pixels):
        return None
    w = score[vs, us].astype(np.float64)
    u = float(np.sum(w * us) / np.sum(w))
    v = float(np.sum(w * vs) / np.sum(w))
    return LedDetection(colour, (u, v), int(len(us)), peak)


def detect_leds(frame: np.ndarray, settings: DetectorSettings = DetectorSettings()) -> dict:
    """{"blue": LedDetection | None, "red": LedDetection | None}."""
    return {c: detect_led(frame, c, settings) for c in COLOURS}
