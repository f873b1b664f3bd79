"""A log–log line plot drawn with numpy into an RGB image (for a Blender without matplotlib).

``draw_loglog(series, ...)`` returns an (H, W, 3) uint8 image, bottom row first (what
``image_io.write_png`` takes): a white canvas, axes with a tick and a label at every decade,
one colour per series (lines and square markers), dashed horizontal lines (e.g. a noise floor)
and a legend in a 3×5-pixel bitmap font scaled ×2 (upper-case letters, digits, a few signs).
"""

import numpy as np

PALETTE = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (23, 190, 207),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34))
GRID = (225, 225, 225)
AXIS = (0, 0, 0)
SCALE = 2  # pixels per font pixel
_FONT = {  # 3 columns × 5 rows, row-major, top row first
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001001001001",
    "8": "111101111101111", "9": "111101111001111", "A": "010101111101101", "B": "110101110101110",
    "C": "011100100100011", "D": "110101101101110", "E": "111100110100111", "F": "111100110100100",
    "G": "011100101101011", "H": "101101111101101", "I": "111010010010111", "J": "001001001101010",
    "K": "101101110101101", "L": "100100100100111", "M": "101111111101101", "N": "110101101101101",
    "O": "010101101101010", "P": "110101110100100", "Q": "010101101110011", "R": "110101110101101",
    "S": "011100010001110", "T": "111010010010010", "U": "101101101101111", "V": "101101101101010",
    "W": "101101111111101", "X": "101101010101101", "Y": "101101010010010", "Z": "111001010100111",
    ".": "000000000000010", "-": "000000111000000", "%": "101001010100101", "/": "001001010100100",
    "(": "010100100100010", ")": "010001001001010", "=": "000111000111000", ":": "000010000010000",
    "+": "000010111010000", ",": "000000000010100", "×": "000101010101000", "²": "110010100110000",
    " ": "000000000000000",
}


def text_width(text):
    """Width in pixels of ``text`` drawn by ``draw_text``."""
    return len(text) * 4 * SCALE


def draw_text(image, x, y, text, colour=AXIS):
    """Draw ``text`` with its top-left corner at pixel (x, y), y counted from the top (in place)."""
    height = image.shape[0]
    for k, char in enumerate(str(text).upper()):  # a handful of characters
        bits = np.array([int(b) for b in _FONT.get(char, _FONT[" "])], dtype=bool).reshape(5, 3)
        mask = np.kron(bits, np.ones((SCALE, SCALE), dtype=bool))
        rows, cols = np.nonzero(mask)
        px, py = x + k * 4 * SCALE + cols, y + rows
        ok = (px >= 0) & (px < image.shape[1]) & (py >= 0) & (py < height)
        image[height - 1 - py[ok], px[ok]] = colour


def _line(image, x0, y0, x1, y1, colour, width=2, dash=0):
    """Draw a segment between pixel coordinates (y from the top) by dense sampling (in place)."""
    height = image.shape[0]
    steps = int(max(abs(x1 - x0), abs(y1 - y0), 1)) * 2 + 1
    t = np.linspace(0.0, 1.0, steps)
    x, y = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
    if dash:
        along = t * np.hypot(x1 - x0, y1 - y0)
        keep = (along // dash) % 2 == 0
        x, y = x[keep], y[keep]
    offsets = np.arange(width) - width // 2
    px = (np.rint(x)[:, None] + offsets[None, :]).astype(np.int64)
    py = (np.rint(y)[:, None] + offsets[None, :]).astype(np.int64)
    px, py = np.repeat(px, width, axis=1).ravel(), np.tile(py, (1, width)).ravel()
    ok = (px >= 0) & (px < image.shape[1]) & (py >= 0) & (py < height)
    image[height - 1 - py[ok], px[ok]] = colour


def _decades(lo, hi):
    return np.arange(np.floor(np.log10(lo)), np.ceil(np.log10(hi)) + 1).astype(int)


def _label(exponent):
    value = 10.0 ** exponent
    return f"{value:g}" if -3 <= exponent <= 4 else f"1E{exponent}"


def draw_loglog(series, hlines=(), width=900, height=600, x_label="", y_label="", title=""):
    """(height, width, 3) uint8 log–log plot, bottom row first.

    series: list of (label, xs, ys) with positive values (others are left out), each joined in its
    given order; hlines: list of
    (label, y) drawn dashed in grey across the plot.
    """
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    points = [(label, np.asarray(x, float), np.asarray(y, float)) for label, x, y in series]
    xs = np.concatenate([x[(x > 0) & (y > 0)] for _, x, y in points] or [np.ones(1)])
    ys = np.concatenate([y[(x > 0) & (y > 0)] for _, x, y in points] + [np.array([h for _, h in hlines if h > 0])])
    xs = xs if len(xs) else np.ones(1)
    ys = ys if len(ys) else np.ones(1)
    x_dec, y_dec = _decades(xs.min(), xs.max()), _decades(ys.min(), ys.max())
    if len(x_dec) < 2:
        x_dec = np.array([x_dec[0], x_dec[0] + 1])
    if len(y_dec) < 2:
        y_dec = np.array([y_dec[0], y_dec[0] + 1])
    left, right, top = 90, width - 20, 40
    legend_rows = len(points) + len(hlines)
    bottom = height - 60 - 14 * legend_rows
    bottom = max(bottom, top + 100)

    def to_px(x, y):
        fx = (np.log10(x) - x_dec[0]) / (x_dec[-1] - x_dec[0])
        fy = (np.log10(y) - y_dec[0]) / (y_dec[-1] - y_dec[0])
        return left + fx * (right - left), bottom - fy * (bottom - top)

    for e in x_dec:
        px, _ = to_px(10.0 ** e, 10.0 ** y_dec[0])
        _line(image, px, top, px, bottom, GRID, width=1)
        _line(image, px, bottom, px, bottom + 6, AXIS)
        label = _label(e)
        draw_text(image, int(px - text_width(label) / 2), bottom + 10, label)
    for e in y_dec:
        _, py = to_px(10.0 ** x_dec[0], 10.0 ** e)
        _line(image, left, py, right, py, GRID, width=1)
        _line(image, left - 6, py, left, py, AXIS)
        label = _label(e)
        draw_text(image, left - 10 - text_width(label), int(py - 5), label)
    _line(image, left, bottom, right, bottom, AXIS)
    _line(image, left, top, left, bottom, AXIS)
    draw_text(image, int((left + right - text_width(x_label)) / 2), bottom + 26, x_label)
    draw_text(image, 10, 12, y_label)
    draw_text(image, int((left + right - text_width(title)) / 2), 12, title)
    for _, h in hlines:
        _, py = to_px(10.0 ** x_dec[0], h)
        _line(image, left, py, right, py, (110, 110, 110), width=2, dash=8)
    row = bottom + 46
    for k, (label, x, y) in enumerate(points):
        colour = PALETTE[k % len(PALETTE)]
        ok = (x > 0) & (y > 0)
        px, py = to_px(x[ok], y[ok])  # joined in the order given (e.g. of a setting)
        for a in range(len(px) - 1):  # the points of one curve
            _line(image, px[a], py[a], px[a + 1], py[a + 1], colour)
        for a in range(len(px)):
            _line(image, px[a] - 3, py[a], px[a] + 3, py[a], colour, width=7)
        _line(image, left, row + 5, left + 24, row + 5, colour, width=4)
        draw_text(image, left + 32, row, label)
        row += 14
    for label, _ in hlines:
        _line(image, left, row + 5, left + 24, row + 5, (110, 110, 110), width=2, dash=6)
        draw_text(image, left + 32, row, label)
        row += 14
    return image
