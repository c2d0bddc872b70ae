"""Text on textures: shop names, sign words, numbers fitted into a box (OpenCV's Hershey fonts).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import cv_colour

FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX,
         cv2.FONT_HERSHEY_COMPLEX, cv2.FONT_HERSHEY_PLAIN)


SHOP_WORDS = ("CAFE", "BAR", "PIZZA", "BAKERY", "PHARMACY", "HOTEL", "BANK", "MARKET", "BOOKS",
              "SHOES", "FASHION", "KEBAB", "SUSHI", "OPTIK", "APOTHEKE", "TABAC", "BOUTIQUE",
              "GROCERY", "DELI", "LAUNDRY", "FLORIST", "BISTRO", "TRATTORIA", "BARBER", "JEWELRY",
              "MOBILE", "TRAVEL", "BURGER", "RAMEN", "PUB", "DENTAL", "OPTICIAN", "KIOSK",
              "POST", "HAIR", "NAILS", "FOTO", "GELATO", "NOODLES", "TAPAS", "WINE", "TEA")


def put_text_fit(img: np.ndarray, text: str, box: tuple[int, int, int, int], rgb, rng: np.random.Generator,
                 font: int | None = None, thickness: int | None = None) -> None:
    """Draw ``text`` centred in ``box`` = (x0, y0, x1, y1) pixels, scaled to fit, in place."""
    x0, y0, x1, y1 = box
    bw, bh = max(1, x1 - x0), max(1, y1 - y0)
    font = FONTS[int(rng.integers(0, len(FONTS)))] if font is None else font
    (tw, th), base = cv2.getTextSize(text, font, 1.0, 1)
    scale = min(bw * 0.9 / max(tw, 1), bh * 0.75 / max(th + base, 1))
    if scale <= 0.05:
        return
    thick = thickness if thickness is not None else max(1, int(round(scale * 2.2)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    org = (int(x0 + (bw - tw) / 2), int(y0 + (bh + th) / 2 - base / 2))
    cv2.putText(img, text, org, font, scale, cv_colour(rgb), thick, cv2.LINE_AA)


def random_word(rng: np.random.Generator) -> str:
    if rng.random() < 0.7:
        w = str(rng.choice(SHOP_WORDS))
        if rng.random() < 0.3:
            w = w + " " + "".join(rng.choice(list("ABCDEFGHIJKLMNOPRSTUVZ"), int(rng.integers(2, 5))))
        return w
    syll = ["LA", "MO", "RI", "TA", "NE", "KO", "SA", "VI", "DO", "ER", "AN", "US", "EL", "OR", "IN"]
    return "".join(rng.choice(syll, int(rng.integers(2, 4))))
