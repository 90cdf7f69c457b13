"""Text on video frames that stays readable on any background, for every overlay agc draws.

OpenCV 5's ``putText`` widens glyphs with the stroke thickness, so the usual trick of a
thick black copy under thin white text no longer lines up (the outline runs past the
text and the words look doubled).  A filled dark box under thin text reads the same on
grass, asphalt or sky and costs one rectangle.
"""

from __future__ import annotations


def draw_label(img, text: str, org: tuple[int, int], colour=(255, 255, 255), scale: float = 0.6) -> None:
    """Draw ``text`` with its baseline's left end at ``org`` (x, y pixels) on a black box, in place."""
    import cv2

    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 4, y - h - 4), (x + w + 4, y + base + 2), (0, 0, 0), cv2.FILLED)
    cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
