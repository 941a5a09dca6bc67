"""The contact sheet of generated frames: a titled column per image kind, one row per frame."""

from __future__ import annotations

import numpy as np
from nocs_studio.io.nocs_files import read_color
from nocs_studio.synth.preview import COLUMN_TITLES, write_preview


def test_the_sheet_has_a_title_over_each_column_and_a_row_per_frame(tiny_camera_dataset, tmp_path):
    sheet = read_color(write_preview(tiny_camera_dataset / "camera" / "val", tmp_path / "sheet.png", frames=2,
                                     tile_width=160))
    assert sheet.shape == (24 + 2 * 120, 4 * 160, 3)  # 160x120 frames, two rows under the 24 px titles
    bar = sheet[:24]
    for k in range(len(COLUMN_TITLES)):
        column = bar[:, k * 160:(k + 1) * 160]
        dark = (column < 100).all(axis=-1)
        assert dark.sum() > 20, COLUMN_TITLES[k]  # text in every column
        assert (column > 240).all(axis=-1).mean() > 0.7  # on white
    assert not np.array_equal(sheet[24:144], sheet[144:])  # two different frames
