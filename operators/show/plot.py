"""A small numpy rasteriser for line plots: log-scale y, linear x, axes, grid,
ticks, a legend and text in a built-in 3x5 bitmap font. It draws the
convergence plot into a Blender Image (convergence.py) and, when matplotlib is
missing, the CLI's convergence PNG (views.convergence_plot, via `png_bytes`).

Blender ships no matplotlib; this needs numpy alone (and zlib for the PNG).
"""
from __future__ import annotations

import math
import struct
import zlib

import numpy as np

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
GRID = (225, 225, 225)
MUTED = (90, 90, 90)
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))

# 3x5 glyphs, rows top to bottom; lowercase is drawn as uppercase
_GLYPHS = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001001010010",
    "8": "111101111101111", "9": "111101111001111",
    "A": "010101111101101", "B": "110101110101110", "C": "011100100100011", "D": "110101101101110",
    "E": "111100110100111", "F": "111100110100100", "G": "011100101101011", "H": "101101111101101",
    "I": "111010010010111", "J": "001001001101010", "K": "101101110101101", "L": "100100100100111",
    "M": "101111111101101", "N": "110101101101101", "O": "010101101101010", "P": "110101110100100",
    "Q": "010101101110011", "R": "110101110101101", "S": "011100010001110", "T": "111010010010010",
    "U": "101101101101111", "V": "101101101101010", "W": "101101111111101", "X": "101101010101101",
    "Y": "101101010010010", "Z": "111001010100111",
    ".": "000000000000010", ",": "000000000010100", "-": "000000111000000", "+": "000010111010000",
    "(": "001010010010001", ")": "100010010010100", ":": "000010000010000", "/": "001001010100100",
    "=": "000111000111000", "|": "010010010010010", "%": "101001010100101", " ": "000000000000000",
    "_": "000000000000111", "?": "111001010000010", "'": "010010000000000", "<": "001010100010001",
    ">": "100010001010100", "[": "011010010010011", "]": "110010010010110", "*": "000101010101000",
}
_FONT = {c: np.array([int(b) for b in bits], bool).reshape(5, 3) for c, bits in _GLYPHS.items()}


class Canvas:
    """(height, width, 4) uint8 RGBA, top row first."""

    def __init__(self, width, height, background=WHITE):
        self.w, self.h = int(width), int(height)
        self.px = np.empty((self.h, self.w, 4), np.uint8)
        self.px[..., :3] = background
        self.px[..., 3] = 255

    def rect(self, x0, y0, x1, y1, colour):
        """Filled, inclusive pixel bounds, clipped."""
        x0, x1 = sorted((int(round(x0)), int(round(x1))))
        y0, y1 = sorted((int(round(y0)), int(round(y1))))
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.w - 1), min(y1, self.h - 1)
        if x0 <= x1 and y0 <= y1:
            self.px[y0:y1 + 1, x0:x1 + 1, :3] = colour

    def line(self, x0, y0, x1, y1, colour, width=1, dash=0):
        """A segment by sampling one point per pixel step; `dash` > 0: on/off runs of that length."""
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        xs = np.rint(np.linspace(x0, x1, n)).astype(int)
        ys = np.rint(np.linspace(y0, y1, n)).astype(int)
        if dash > 0:
            keep = (np.arange(n) // dash) % 2 == 0
            xs, ys = xs[keep], ys[keep]
        for dx in range(width):
            for dy in range(width):
                x, y = xs + dx - width // 2, ys + dy - width // 2
                ok = (x >= 0) & (x < self.w) & (y >= 0) & (y < self.h)
                self.px[y[ok], x[ok], :3] = colour

    def polyline(self, xs, ys, colour, width=2, dash=0):
        if len(xs) == 1:
            self.rect(xs[0] - 2, ys[0] - 2, xs[0] + 2, ys[0] + 2, colour)
        for i in range(len(xs) - 1):
            self.line(xs[i], ys[i], xs[i + 1], ys[i + 1], colour, width, dash)

    def text(self, x, y, s, colour=BLACK, scale=2, anchor="left"):
        """Text with its top at y; anchor left, centre or right at x. Returns its width."""
        s = str(s).upper()
        tw = text_width(s, scale)
        x = x - tw // 2 if anchor == "centre" else x - tw if anchor == "right" else x
        for i, c in enumerate(s):
            g = _FONT.get(c, _FONT["?"])
            gy, gx = np.nonzero(np.kron(g, np.ones((scale, scale), bool)))
            px, py = gx + x + i * 4 * scale, gy + y
            ok = (px >= 0) & (px < self.w) & (py >= 0) & (py < self.h)
            self.px[py[ok], px[ok], :3] = colour
        return tw


def text_width(s, scale=2):
    return max(len(s) * 4 * scale - scale, 0)


def nice_ticks(lo, hi, target=5):
    """Round tick positions covering [lo, hi] (linear)."""
    if not hi > lo:
        hi = lo + 1.0
    raw = (hi - lo) / target
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.floor(lo / step) * step
    ticks = [first + i * step for i in range(int(math.ceil((hi - first) / step)) + 1)]
    return ticks, step


def _tick_label(v, step):
    if step >= 1 and abs(v) < 1e6:
        return f"{v:.0f}"
    digits = max(0, -int(math.floor(math.log10(step))))
    return f"{v:.{min(digits, 4)}f}"


def plot_rgba(panels, title="", width=1000, height=420, empty_text="no data"):
    """Side-by-side log-y plots. `panels`: [{"xlabel", "ylabel", "series": [(label, xs,
    ys, dash)]}], ys > 0 (clamped to 1e-12). Returns (height, width, 4) uint8, top row first."""
    cv = Canvas(width, height)
    top = 34 if title else 12
    if title:
        cv.text(width // 2, 10, title[:width // 8], scale=2, anchor="centre")
    n = max(len(panels), 1)
    pw = width // n
    for k, panel in enumerate(panels):
        _panel(cv, panel, k * pw, top, pw, height - top, empty_text)
    return cv.px


def _panel(cv, panel, ox, oy, pw, ph, empty_text):
    left, right, bottom = 78, 14, 44
    x0, x1 = ox + left, ox + pw - right
    y0, y1 = oy + 6, oy + ph - bottom            # plot box, y0 the top edge
    series = [(lab, np.asarray(xs, float), np.maximum(np.asarray(ys, float), 1e-12), dash)
              for lab, xs, ys, dash in panel.get("series", ()) if len(xs)]
    if series:
        allx = np.concatenate([s[1] for s in series])
        ally = np.concatenate([s[2] for s in series])
        xlo, xhi = min(0.0, float(allx.min())), float(allx.max())
        dlo = math.floor(math.log10(float(ally.min())))
        dhi = math.ceil(math.log10(float(ally.max())))
    else:
        xlo, xhi, dlo, dhi = 0.0, 1.0, -3, 0
    if dhi <= dlo:
        dhi = dlo + 1
    ticks, step = nice_ticks(xlo, xhi if xhi > xlo else xlo + 1.0)
    xlo, xhi = ticks[0], ticks[-1]

    def X(v):
        return x0 + (np.asarray(v, float) - xlo) / (xhi - xlo) * (x1 - x0)

    def Y(v):
        return y1 - (np.log10(v) - dlo) / (dhi - dlo) * (y1 - y0)

    # grid and ticks: decades on y (every other when crowded), nice steps on x
    every = max(1, int(math.ceil((dhi - dlo) / 8)))
    for d in range(dlo, dhi + 1):
        yy = float(Y(10.0 ** d))
        if d % every == 0:
            cv.line(x0, yy, x1, yy, GRID)
            cv.line(x0 - 5, yy, x0, yy, BLACK)
            cv.text(x0 - 8, int(yy) - 5, f"1e{d}", anchor="right")
        for m in range(2, 10):     # minor ticks inside the decade
            if d < dhi:
                ym = float(Y(m * 10.0 ** d))
                cv.line(x0 - 2, ym, x0, ym, BLACK)
    for t in ticks:
        xx = float(X(t))
        cv.line(xx, y0, xx, y1, GRID)
        cv.line(xx, y1, xx, y1 + 5, BLACK)
        cv.text(int(xx), y1 + 9, _tick_label(t, step), anchor="centre")
    for a, b, c, d in ((x0, y0, x1, y0), (x0, y1, x1, y1), (x0, y0, x0, y1), (x1, y0, x1, y1)):
        cv.line(a, b, c, d, BLACK)
    cv.text((x0 + x1) // 2, y1 + 26, panel.get("xlabel", ""), anchor="centre")
    ylab = panel.get("ylabel", "")
    if ylab:
        cv.text(x0 + 6, y0 + 6, ylab, colour=MUTED)
    if not series:
        cv.text((x0 + x1) // 2, (y0 + y1) // 2 - 5, empty_text, colour=MUTED, anchor="centre")
        return
    for i, (lab, xs, ys, dash) in enumerate(series):
        cv.polyline(X(xs), Y(ys), PALETTE[i % len(PALETTE)], width=2, dash=6 if dash else 0)
    # legend: top right, one row per series
    rows = [(lab[:48], PALETTE[i % len(PALETTE)], dash) for i, (lab, _, _, dash) in enumerate(series)]
    lw = max(text_width(r[0]) for r in rows) + 34
    lx, ly = x1 - lw - 6, y0 + 22 if ylab else y0 + 6
    cv.rect(lx, ly, lx + lw, ly + 14 * len(rows) + 6, WHITE)
    for j, (lab, colour, dash) in enumerate(rows):
        yy = ly + 6 + 14 * j
        cv.line(lx + 4, yy + 5, lx + 24, yy + 5, colour, width=2, dash=5 if dash else 0)
        cv.text(lx + 30, yy, lab)


def png_bytes(rgba):
    """A minimal RGBA PNG (8 bits per channel) of (height, width, 4) uint8, top row first."""
    rgba = np.ascontiguousarray(rgba, np.uint8)
    h, w = rgba.shape[:2]
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgba.reshape(h, w * 4)], axis=1).tobytes()

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def write_png(path, rgba):
    with open(path, "wb") as f:
        f.write(png_bytes(rgba))
    return path
