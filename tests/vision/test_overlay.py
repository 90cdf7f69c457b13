"""Overlay text: everything ``agc track`` draws for its figures stays inside the label's box."""

import numpy as np

from ground.commands.track import annotate
from ground.vision.detection import Detection


def test_track_label_stays_inside_its_box():
    import cv2

    frame = np.full((240, 640, 3), 90, np.uint8)
    before = frame.copy()
    annotate(frame, Detection.lost("no marker found"), None, None)
    (w, h), base = cv2.getTextSize("no marker found", cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
    y = 240 - 12
    changed = np.argwhere((frame != before).any(axis=2))
    assert len(changed)
    # rows y-h-4 .. y+base+2, columns 6 .. 14+w: the text and its backdrop, nothing beyond
    assert changed[:, 0].min() >= y - h - 4 and changed[:, 0].max() <= y + base + 2
    assert changed[:, 1].min() >= 6 and changed[:, 1].max() <= 14 + w
    # readable: the glyphs are light on a dark box
    box = frame[y - h - 4:y + base + 3, 6:15 + w]
    assert (box.max(axis=2) > 200).any() and (box.max(axis=2) < 10).mean() > 0.5
