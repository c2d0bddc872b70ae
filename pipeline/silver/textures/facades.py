"""Facade tiles: upper storeys (window grids with frames, sills, mullions, shutters and
varied glass), side walls, ground floors (shop fronts with signs, doors, graffiti shutters)
and their night-time emissive maps (lit windows, shops and signs).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.silver.textures.basics import FACADE_PPM, cv_colour, jitter, modulate, noise, px, solid
from pipeline.silver.textures.lettering import put_text_fit, random_word
from pipeline.silver.textures.walls import FacadeStyle, wall_base


def _glass(rng: np.random.Generator, h: int, w: int, lit: float = 0.0) -> np.ndarray:
    """A window pane: sky reflection gradient, interior, curtains or blinds."""
    ys = np.linspace(0.0, 1.0, max(h, 1), dtype=np.float32)[:, None, None]
    sky_top = jitter(rng, (0.62, 0.7, 0.8), 0.08)
    sky_bot = jitter(rng, (0.25, 0.3, 0.36), 0.05)
    refl = sky_top * (1 - ys) + sky_bot * ys
    interior = jitter(rng, (0.1, 0.09, 0.08), 0.03)
    mix = rng.uniform(0.25, 0.8)
    img = np.broadcast_to(refl * mix + interior * (1 - mix), (h, w, 3)).copy()
    # reflected opposite facade / clouds: blobs
    img = modulate(img, noise(rng, h, w, max(h, w) * 0.25, 1.0), rng.uniform(0.05, 0.2))
    r = rng.random()
    if r < 0.3:  # curtains: vertical folds
        cur = jitter(rng, [(0.85, 0.82, 0.75), (0.7, 0.3, 0.25), (0.9, 0.9, 0.9), (0.5, 0.55, 0.6)]
                     [int(rng.integers(0, 4))], 0.05)
        cover = int(w * rng.uniform(0.2, 0.5))
        xs = np.arange(w, dtype=np.float32)[None, :]
        folds = (0.85 + 0.15 * np.sin(xs * rng.uniform(0.6, 1.2)))[..., None]
        for side in ("l", "r") if rng.random() < 0.6 else ("l",):
            sl = slice(0, cover) if side == "l" else slice(w - cover, w)
            img[:, sl] = cur * folds[:, sl] * (0.8 + 0.2 * mix)
    elif r < 0.45:  # blinds
        blind = jitter(rng, (0.8, 0.78, 0.72), 0.05)
        down = int(h * rng.uniform(0.2, 0.9))
        rows = (np.arange(down) % 4 == 0)[:, None, None]
        img[:down] = np.where(rows, blind * 0.7, blind)
    elif r < 0.6:  # a lamp / furniture silhouette inside
        cx, cy = int(rng.integers(0, max(w, 1))), int(h * rng.uniform(0.5, 0.9))
        cv2.rectangle(img, (cx - w // 4, cy), (cx + w // 4, h), cv_colour(interior * 0.6), -1)
    if lit > 0:
        img = img * (1 - lit) + np.asarray((1.0, 0.85, 0.55), np.float32) * lit
    # diagonal glare streak
    if rng.random() < 0.4:
        xs = np.arange(w, dtype=np.float32)[None, :]
        yy = np.arange(h, dtype=np.float32)[:, None]
        d = np.abs((xs - yy * rng.uniform(0.3, 1.0)) - rng.uniform(0, w)) / max(w, 1)
        img += (np.clip(0.12 - d, 0, None) * rng.uniform(1.5, 3.5))[..., None]
    return img


def _shop_interior(rng: np.random.Generator, h: int, w: int, lit: float) -> np.ndarray:
    """A display window: lit interior (back wall, shelves, goods, ceiling lights) behind
    a faint reflection of the street."""
    back = jitter(rng, [(0.75, 0.72, 0.65), (0.35, 0.3, 0.28), (0.85, 0.85, 0.85), (0.5, 0.4, 0.3)]
                  [int(rng.integers(0, 4))], 0.05) * (0.45 + 0.5 * lit)
    img = solid(h, w, back)
    ys = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    img *= 0.75 + 0.35 * ys[::-1] * 0.5
    n_shelves = int(rng.integers(2, 5))
    for k in range(n_shelves):
        y = int(h * (0.25 + 0.6 * k / max(1, n_shelves)))
        cv2.rectangle(img, (0, y), (w - 1, y + 2), cv_colour(back * 0.5), -1)
        x = int(rng.integers(0, 6))
        while x < w - 3:
            bw, bh = int(rng.integers(3, 10)), int(rng.integers(4, max(5, h // 6)))
            goods = rng.random(3) * 0.5 + rng.random() * 0.4
            cv2.rectangle(img, (x, y - bh), (x + bw, y - 1), cv_colour(goods * (0.4 + 0.6 * lit)), -1)
            x += bw + int(rng.integers(1, 6))
    if rng.random() < 0.5:  # counter / mannequin / person silhouette
        cx = int(rng.uniform(0.2, 0.8) * w)
        cv2.rectangle(img, (cx - w // 8, int(h * 0.65)), (cx + w // 8, h - 1), cv_colour(back * 0.4), -1)
        cv2.circle(img, (cx, int(h * 0.35)), max(2, h // 14), cv_colour((0.3, 0.25, 0.22)), -1)
        cv2.rectangle(img, (cx - h // 12, int(h * 0.4)), (cx + h // 12, int(h * 0.65)), cv_colour(rng.random(3) * 0.5), -1)
    for x in range(int(rng.integers(5, 25)), w, int(rng.integers(25, 60))):  # ceiling lights
        cv2.rectangle(img, (x, 1), (x + 8, 3), cv_colour((1.0, 0.97, 0.9)), -1)
    refl = _glass(rng, h, w)
    a = rng.uniform(0.2, 0.4)
    return img * (1 - a) + refl * a


def _window(img: np.ndarray, rng: np.random.Generator, style: FacadeStyle, x0: int, y0: int, x1: int, y1: int,
            ppm: float, glass: list | None = None) -> None:
    """Draw one window (frame, glass, mullions, sill, lintel, reveal shadow) in place; its pane
    box (x0, y0, x1, y1, kind) is appended to ``glass`` (for night-time emissive maps)."""
    h, w = y1 - y0, x1 - x0
    if h < 4 or w < 4:
        return
    fr = max(1, int(round(0.06 * ppm)))
    trim = style.trim
    # lintel / surround
    if style.kind == "brick" and rng.random() < 0.8:
        cv2.rectangle(img, (x0 - 1, y0 - int(0.12 * ppm)), (x1, y0), cv_colour(style.wall * 0.78), -1)
    elif style.kind in ("plaster", "stone") and rng.random() < 0.7:
        sr = max(2, int(0.1 * ppm))
        cv2.rectangle(img, (x0 - sr, y0 - sr), (x1 + sr - 1, y1 + sr - 1), cv_colour(np.clip(style.wall * 1.12, 0, 1)), -1)
    # reveal shadow (the window is recessed)
    cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), cv_colour(style.wall * 0.45), -1)
    rv = max(1, int(0.05 * ppm))
    gx0, gy0, gx1, gy1 = x0 + rv, y0 + rv, x1 - 1, y1 - 1
    img[gy0:gy1, gx0:gx1] = trim
    glass_img = _glass(rng, gy1 - gy0 - 2 * fr, gx1 - gx0 - 2 * fr)
    img[gy0 + fr:gy1 - fr, gx0 + fr:gx1 - fr] = glass_img
    if glass is not None:
        glass.append((gx0 + fr, gy0 + fr, gx1 - fr, gy1 - fr, "window"))
    gw, gh = gx1 - gx0, gy1 - gy0
    m = style.mullion
    mt = max(1, fr - 1)
    if m in ("cross", "vertical", "grid") and gw > 10:
        cx = gx0 + gw // 2
        cv2.rectangle(img, (cx - mt // 2, gy0), (cx + (mt + 1) // 2, gy1 - 1), cv_colour(trim), -1)
    if m in ("cross", "tee", "grid") and gh > 10:
        cy = gy0 + int(gh * (0.35 if m == "tee" else 0.5))
        cv2.rectangle(img, (gx0, cy - mt // 2), (gx1 - 1, cy + (mt + 1) // 2), cv_colour(trim), -1)
    if m == "grid" and gw > 20:
        for fxx in (0.25, 0.75):
            cx = gx0 + int(gw * fxx)
            cv2.line(img, (cx, gy0), (cx, gy1 - 1), cv_colour(trim), 1)
    # sill with a shadow under it
    sh = max(2, int(0.06 * ppm))
    cv2.rectangle(img, (x0 - sh, y1), (x1 + sh - 1, y1 + sh), cv_colour(np.clip(style.trim * 0.9 + 0.08, 0, 1)), -1)
    cv2.rectangle(img, (x0 - sh, y1 + sh), (x1 + sh - 1, y1 + sh + max(1, sh // 2)), cv_colour(style.wall * 0.6), -1)
    # shutters
    if style.shutters:
        sc = jitter(rng, [(0.25, 0.4, 0.3), (0.55, 0.3, 0.2), (0.3, 0.35, 0.45), (0.85, 0.85, 0.8)]
                    [int(rng.integers(0, 4))], 0.03)
        sw = w // 2
        for sx0 in (x0 - sw - 1, x1 + 1):
            if sx0 < 0 or sx0 + sw > img.shape[1]:
                continue
            img[y0:y1, sx0:sx0 + sw] = sc
            slats = (np.arange(y1 - y0) % 3 == 0)[:, None, None]
            img[y0:y1, sx0:sx0 + sw] = np.where(slats, sc * 0.7, sc)


def facade_upper(rng: np.random.Generator, style: FacadeStyle, ppm: float = FACADE_PPM,
                 glass: list | None = None) -> np.ndarray:
    """Two bays by two floors of upper storeys (periodic wall, varied windows)."""
    tw, th = style.tile_w, style.tile_h
    w, h = px(tw, ppm), px(th, ppm)
    img = wall_base(rng, style, h, w, ppm, tw, th)
    bay_px, floor_px = w / 2.0, h / 2.0     # exact tile fractions (sizes are rounded to 8 texels)
    for fl in range(2):
        floor_top = h - int(round((fl + 1) * floor_px))  # image rows grow downwards
        floor_bot = h - int(round(fl * floor_px))
        if style.kind == "glass":
            # spandrel band + full-width glazing with mullions
            sp = int(0.45 * ppm)
            img[floor_bot - sp:floor_bot] = style.wall * 0.75
            gy0, gy1 = floor_top + int(0.08 * ppm), floor_bot - sp
            for b in range(2):
                gx0 = int(round(b * bay_px)) + 2
                gx1 = int(round((b + 1) * bay_px)) - 2
                g = _glass(rng, gy1 - gy0, gx1 - gx0)
                tint = np.asarray(style.wall, np.float32) * 1.6
                img[gy0:gy1, gx0:gx1] = g * 0.5 + tint * 0.5 * (0.8 + 0.4 * g.mean(-1, keepdims=True))
                if glass is not None:
                    glass.append((gx0, gy0, gx1, gy1, "office"))
            for b in range(3):
                mx = int(round(b * bay_px))
                img[:, max(0, mx - 2):mx + 2] = style.trim * 0.6
            continue
        if style.kind in ("plaster", "stone") and rng.random() < 0.9:  # string course per floor
            band = max(2, int(0.12 * ppm))
            img[floor_bot - band:floor_bot] = np.clip(style.wall * 1.1, 0, 1)
            img[floor_bot - band - 1:floor_bot - band] = style.wall * 0.7
        for b in range(2):
            cx = (b + 0.5) * bay_px
            x0, x1 = int(round(cx - style.win_w * ppm / 2)), int(round(cx + style.win_w * ppm / 2))
            y1 = floor_bot - int(round(style.sill_h * ppm))
            y0 = y1 - int(round(style.win_h * ppm))
            _window(img, rng, style, x0, max(y0, floor_top + 2), x1, y1, ppm, glass)
            r = rng.random()
            if r < 0.12:   # air conditioner under the window
                aw, ah = int(0.7 * ppm), int(0.45 * ppm)
                ax0, ay0 = int(cx - aw / 2), y1 + int(0.15 * ppm)
                if ay0 + ah < floor_bot:
                    cv2.rectangle(img, (ax0, ay0), (ax0 + aw, ay0 + ah), cv_colour((0.85, 0.85, 0.82)), -1)
                    cv2.circle(img, (ax0 + aw // 2, ay0 + ah // 2), ah // 3, cv_colour((0.35, 0.35, 0.35)), 1)
                    cv2.line(img, (ax0, ay0 + ah), (ax0 + aw, ay0 + ah), cv_colour(style.wall * 0.5), 2)
            elif r < 0.22:  # flower box on the sill
                fw = x1 - x0
                fb = y1 + max(2, int(0.06 * ppm))
                cv2.rectangle(img, (x0, fb), (x1, fb + int(0.18 * ppm)), cv_colour((0.45, 0.25, 0.15)), -1)
                for _ in range(12):
                    c = (0.8, 0.1, 0.2) if rng.random() < 0.5 else (0.9, 0.8, 0.2)
                    cv2.circle(img, (int(x0 + rng.random() * fw), int(fb - rng.random() * 0.15 * ppm)),
                               int(rng.integers(1, 3)), cv_colour(c if rng.random() < 0.4 else (0.15, 0.4, 0.12)), -1)
    if style.kind not in ("glass",) and rng.random() < 0.5:  # a downpipe at the tile's left edge
        x = int(rng.uniform(0.05, 0.15) * ppm)
        pw = max(2, int(0.1 * ppm))
        pc = jitter(rng, (0.45, 0.45, 0.47), 0.05)
        img[:, x:x + pw] = pc
        img[:, x + pw - 1:x + pw] = pc * 0.6
        img[:, x + pw:x + pw + 2] *= 0.7                                   # shadow on the wall
        for y in range(int(rng.integers(0, 20)), h, int(1.5 * ppm)):      # brackets
            img[y:y + 2, x - 1:x + pw + 1] = pc * 0.5
    return img


def facade_side(rng: np.random.Generator, style: FacadeStyle, ppm: float = FACADE_PPM,
                glass: list | None = None) -> np.ndarray:
    """A side (party) wall of the style: mostly blank, sometimes a small window, stains, a poster."""
    tw, th = style.tile_w, style.tile_h
    w, h = px(tw, ppm), px(th, ppm)
    st = style if style.kind != "glass" else FacadeStyle(**{**style.__dict__, "kind": "concrete",
                                                             "wall": np.clip(style.wall * 2.2, 0, 0.8)})
    img = wall_base(rng, st, h, w, ppm, tw, th)
    if rng.random() < 0.5:
        cx = int(rng.uniform(0.3, 0.7) * w)
        y1 = h - int(style.floor_h * ppm * rng.uniform(0.3, 0.4))
        ww, wh = int(0.6 * ppm), int(0.8 * ppm)
        _window(img, rng, st, cx - ww // 2, y1 - wh, cx + ww // 2, y1, ppm, glass)
    return img


def _graffiti(img: np.ndarray, rng: np.random.Generator, box) -> None:
    x0, y0, x1, y1 = box
    for _ in range(int(rng.integers(1, 4))):
        col = jitter(rng, [(0.9, 0.2, 0.5), (0.2, 0.6, 0.9), (0.1, 0.1, 0.1), (0.95, 0.85, 0.2), (0.3, 0.8, 0.3)]
                     [int(rng.integers(0, 5))], 0.05)
        pts = np.column_stack([rng.uniform(x0, x1, 7), rng.uniform(y0, y1, 7)]).astype(np.int32)
        cv2.polylines(img, [pts], False, cv_colour(col), int(rng.integers(2, 5)), cv2.LINE_AA)
    if rng.random() < 0.6:
        put_text_fit(img, random_word(rng)[:6], (x0, y0, x1, y1), jitter(rng, (0.9, 0.3, 0.2), 0.2), rng)


def facade_ground(rng: np.random.Generator, style: FacadeStyle, kind: str, ppm: float = FACADE_PPM,
                  glass: list | None = None) -> np.ndarray:
    """A two-bay ground-floor tile: ``shop`` (display windows, sign with text, door),
    ``door`` (entrance with small windows) or ``shutter`` (rolling shutter, graffiti)."""
    tw, th = style.tile_w, style.ground_h
    w, h = px(tw, ppm), px(th, ppm)
    base_style = style if style.kind != "glass" else FacadeStyle(**{**style.__dict__, "kind": "stone",
                                                                     "wall": jitter(rng, (0.5, 0.5, 0.5), 0.1)})
    img = wall_base(rng, base_style, h, w, ppm, tw, th, panels=False)
    # plinth: darker band at the bottom, dirt
    pl = int(0.35 * ppm)
    img[h - pl:] *= 0.72
    img = modulate(img, np.clip(np.linspace(-1, 0.6, h, dtype=np.float32)[:, None] * np.ones((1, w), np.float32),
                                0, None), -0.25)
    # cornice band separating the ground floor from the upper floors
    cb = max(3, int(0.18 * ppm))
    img[:cb] = np.clip(style.trim * 0.8 + 0.1, 0, 1)
    img[cb:cb + 2] *= 0.55
    if kind == "shop":
        sign_h = int(rng.uniform(0.5, 0.8) * ppm)
        sx0, sx1 = int(0.15 * ppm), w - int(0.15 * ppm)
        sy0 = cb + int(0.15 * ppm)
        board = jitter(rng, [(0.1, 0.1, 0.12), (0.7, 0.1, 0.1), (0.1, 0.3, 0.6), (0.1, 0.45, 0.25),
                             (0.95, 0.95, 0.92), (0.9, 0.75, 0.1), (0.5, 0.2, 0.5)][int(rng.integers(0, 7))], 0.04)
        cv2.rectangle(img, (sx0, sy0), (sx1, sy0 + sign_h), cv_colour(board), -1)
        txt_col = (0.95, 0.95, 0.95) if board.mean() < 0.5 else (0.08, 0.08, 0.1)
        put_text_fit(img, random_word(rng), (sx0 + 4, sy0 + 2, sx1 - 4, sy0 + sign_h - 2), txt_col, rng)
        # display window(s) + door
        gy0 = sy0 + sign_h + int(0.2 * ppm)
        gy1 = h - pl
        door_w = int(rng.uniform(0.9, 1.2) * ppm)
        door_x = int(rng.uniform(0.1, 0.9) * (w - door_w))
        frame = jitter(rng, [(0.15, 0.15, 0.15), (0.6, 0.6, 0.62), (0.35, 0.2, 0.1), board * 0.8]
                       [int(rng.integers(0, 4))], 0.02)
        cv2.rectangle(img, (sx0, gy0), (sx1, h - 1), cv_colour(frame), -1)
        fr = max(2, int(0.07 * ppm))
        for (a, b) in ((sx0 + fr, door_x - fr), (door_x + door_w + fr, sx1 - fr)):
            if b - a > 6:
                img[gy0 + fr:gy1 - fr, a:b] = _shop_interior(rng, gy1 - gy0 - 2 * fr, b - a, rng.uniform(0.3, 1.0))
                if glass is not None:
                    glass.append((a, gy0 + fr, b, gy1 - fr, "shop"))
                if rng.random() < 0.5:  # stickers / opening hours on the glass
                    put_text_fit(img, str(rng.choice(["OPEN", "SALE", "-50%", "NEW", "8-20", "WIFI"])),
                                 (a + 4, gy0 + fr + 4, min(b, a + int(0.9 * ppm)), gy0 + fr + int(0.35 * ppm)),
                                 (0.95, 0.95, 0.95) if rng.random() < 0.5 else (0.8, 0.1, 0.1), rng)
        dg = _glass(rng, h - gy0 - 2 * fr, door_w - 2 * fr)
        img[gy0 + fr:h - fr, door_x + fr:door_x + door_w - fr] = dg * 0.7
        if glass is not None:
            glass.append((door_x + fr, gy0 + fr, door_x + door_w - fr, h - fr, "shop"))
            glass.append((sx0, cb + int(0.15 * ppm), sx1, cb + int(0.15 * ppm) + sign_h, "sign"))
        cv2.line(img, (door_x + door_w - 3 * fr, gy0 + (h - gy0) // 2),
                 (door_x + door_w - 3 * fr, gy0 + (h - gy0) // 2 + int(0.3 * ppm)), cv_colour((0.8, 0.8, 0.8)), 2)
    elif kind == "door":
        door_w = int(rng.uniform(1.1, 1.6) * ppm)
        door_h = int(rng.uniform(2.2, 2.7) * ppm)
        dx = int(rng.uniform(0.2, 0.8) * (w - door_w))
        dcol = jitter(rng, [(0.35, 0.2, 0.1), (0.15, 0.15, 0.15), (0.2, 0.3, 0.45), (0.5, 0.1, 0.1),
                            (0.25, 0.35, 0.25)][int(rng.integers(0, 5))], 0.03)
        cv2.rectangle(img, (dx - 4, h - door_h - 4), (dx + door_w + 4, h), cv_colour(style.trim), -1)
        cv2.rectangle(img, (dx, h - door_h), (dx + door_w, h), cv_colour(dcol), -1)
        img[h - door_h:h, dx:dx + door_w] = modulate(img[h - door_h:h, dx:dx + door_w],
                                                     noise(rng, door_h, door_w, 2.0, 1.5), 0.06)
        for k in range(2):  # panels
            px0 = dx + int(door_w * (0.1 + 0.45 * k))
            cv2.rectangle(img, (px0, h - door_h + 8), (px0 + int(door_w * 0.35), h - door_h // 2),
                          cv_colour(dcol * 0.75), 2)
        cv2.rectangle(img, (dx + door_w // 8, h - door_h - int(0.5 * ppm)),
                      (dx + door_w - door_w // 8, h - door_h - 6), cv_colour(style.trim), -1)
        fy0, fy1 = h - door_h - int(0.5 * ppm) + 2, h - door_h - 8
        fx0, fx1 = dx + door_w // 8 + 2, dx + door_w - door_w // 8 - 2
        if fy1 - fy0 > 2 and fx1 - fx0 > 2:
            img[fy0:fy1, fx0:fx1] = _glass(rng, fy1 - fy0, fx1 - fx0)
        put_text_fit(img, str(int(rng.integers(1, 180))), (dx + door_w + 6, h - door_h, dx + door_w + int(0.4 * ppm),
                                                          h - door_h + int(0.3 * ppm)), (0.1, 0.1, 0.1), rng)
        for k in range(2):
            cx = int((0.25 + 0.5 * k) * w)
            if abs(cx - (dx + door_w / 2)) > door_w:
                ww, wh = int(style.win_w * ppm), int(style.win_h * ppm * 0.9)
                _window(img, rng, style, cx - ww // 2, h - pl - wh - int(0.5 * ppm), cx + ww // 2,
                        h - pl - int(0.5 * ppm), ppm, glass)
    else:  # shutter (garage / closed shop) with graffiti
        sx0, sx1 = int(0.3 * ppm), w - int(0.3 * ppm)
        sy0 = cb + int(0.6 * ppm)
        metal = jitter(rng, (0.55, 0.56, 0.58), 0.06)
        cv2.rectangle(img, (sx0 - 3, sy0 - 3), (sx1 + 3, h), cv_colour(style.wall * 0.5), -1)
        sh = img[sy0:h, sx0:sx1]
        sh[:] = metal
        ribs = (np.arange(h - sy0) % max(3, int(0.1 * ppm)) < 2)[:, None, None]
        sh[:] = np.where(ribs, metal * 0.7, metal)
        sh[:] = modulate(sh, noise(rng, h - sy0, sx1 - sx0, 8.0, 1.2), 0.08)
        _graffiti(img, rng, (sx0 + 5, sy0 + (h - sy0) // 3, sx1 - 5, h - 5))
        img[sy0:sy0 + int(0.25 * ppm), sx0:sx1] *= 0.75  # shutter box
    return img


def night_emission(rng: np.random.Generator, tile: np.ndarray, glass: list, lit_fraction: float = 0.35
                   ) -> np.ndarray:
    """An emissive map for a facade tile (uint8) at night: lit windows (warm, varied, some with
    curtains), shop fronts and signs (their own pixels, lit); black elsewhere."""
    h, w = tile.shape[:2]
    diffuse = tile.astype(np.float32) / 255.0
    em = np.zeros((h, w, 3), np.float32)
    for x0, y0, x1, y1, kind in glass:
        x0, y0, x1, y1 = max(0, int(x0)), max(0, int(y0)), min(w, int(x1)), min(h, int(y1))
        if x1 <= x0 or y1 <= y0:
            continue
        p = {"shop": 0.85, "sign": 0.6, "office": 0.45}.get(kind, lit_fraction)
        if rng.random() >= p:
            continue
        warm = jitter(rng, [(1.0, 0.78, 0.45), (1.0, 0.88, 0.65), (0.85, 0.9, 1.0), (1.0, 0.7, 0.35)]
                      [int(rng.integers(0, 4))], 0.04)
        level = float(rng.uniform(0.35, 1.0)) if kind != "sign" else float(rng.uniform(0.6, 1.0))
        own = diffuse[y0:y1, x0:x1]
        if kind in ("shop", "sign"):
            patch = np.clip(own * (0.6 + 0.9 * warm * level), 0, 1)
        else:
            patch = warm * level * (0.55 + 0.45 * own.mean(-1, keepdims=True) / max(float(own.mean()), 1e-3))
        if kind in ("window", "office"):
            yy = np.linspace(0, 1, y1 - y0, dtype=np.float32)[:, None, None]
            patch *= 0.7 + 0.3 * yy                         # the ceiling lamp's falloff
            if rng.random() < 0.4:                            # a curtain / silhouette
                c0 = int(rng.uniform(0, 0.6) * (x1 - x0))
                patch[:, c0:c0 + max(1, (x1 - x0) // 3)] *= 0.35
        em[y0:y1, x0:x1] = patch
    return em
