# SPDX-License-Identifier: BSD-3-Clause
# Render docs/images/camera_views.png with the library: an orientation phantom whose six
# faces carry the letters of the patient directions (L, R, A, P, S, I), each readable from
# outside that face, inside a translucent box. Regenerate: python docs/camera_figure.py
import numpy as np
from PIL import Image, ImageDraw, ImageFont

import shearcast as sc

N = 72


def letter(ch: str) -> np.ndarray:
    """A 40x40 boolean mask of a letter, row 0 at the top."""
    img = Image.new("L", (40, 40), 0)
    ImageDraw.Draw(img).text(
        (20, 20), ch, fill=255, anchor="mm", font=ImageFont.load_default(size=36)
    )
    return np.asarray(img) > 128


arr = np.zeros((N, N, N), np.int16)  # (k, j, i) = (z, y, x); x -> L, y -> P, z -> S
arr[8:-8, 8:-8, 8:-8] = 100
lo, hi = 16, 56  # the 40-voxel square each letter occupies on its face
rows = np.arange(40)
for ch, axis, side in [
    ("L", 0, +1),
    ("R", 0, -1),
    ("P", 1, +1),
    ("A", 1, -1),
    ("S", 2, +1),
    ("I", 2, -1),
]:
    m = letter(ch)
    slab = slice(N - 8, N - 2) if side > 0 else slice(2, 8)
    r, c = np.nonzero(m)
    # Map the letter's (row, column) to the face's two in-plane axes as seen from outside.
    up = hi - 1 - r  # rows run down the letter
    if axis == 0:  # x face, seen from that side: right is +y from the left (-y from the right)
        cy = lo + c if side > 0 else hi - 1 - c
        for s in range(slab.start, slab.stop):
            arr[up, cy, s] = 300
    elif axis == 1:  # y face: from anterior right is +x; from posterior right is -x
        cx = lo + c if side < 0 else hi - 1 - c
        for s in range(slab.start, slab.stop):
            arr[up, s, cx] = 300
    else:  # z face: from superior right is +x, up is +y; from inferior right is +x, up is -y
        cx = lo + c
        cy = up if side > 0 else lo + (hi - 1 - up)
        for s in range(slab.start, slab.stop):
            arr[s, cy, cx] = 300
vol = sc.Volume.from_array(arr, spacing=(1.0, 1.0, 1.0))
tf = sc.TransferFunction(
    opacity=[(50, 0.0), (100, 0.02), (180, 0.02), (250, 0.9)],
    color=[(100, (0.75, 0.75, 0.8)), (180, (0.75, 0.75, 0.8)), (250, (0.95, 0.55, 0.1))],
)
r = sc.Renderer(vol, tf)
tiles = []
for name in ["anterior", "posterior", "left", "right", "superior", "inferior"]:
    cam = sc.Camera.standard(name, zoom=1.25)
    img = Image.fromarray(r.render(cam, size=(220, 220), step=0.5, background=(1, 1, 1)))
    ImageDraw.Draw(img).text(
        (6, 4),
        f"{name}: azimuth {cam.azimuth:g}, elevation {cam.elevation:g}",
        fill=(0, 0, 0),
    )
    tiles.append(np.asarray(img))
sheet = np.concatenate(
    [np.concatenate(tiles[:3], axis=1), np.concatenate(tiles[3:], axis=1)], axis=0
)
sc.save_image(sheet, "docs/images/camera_views.png")
