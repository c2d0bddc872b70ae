"""Reading a rendered video's depth stack (:func:`pipeline.silver.generate.load_depth`)."""

import numpy as np

from pipeline.core.layout import SyntheticVideo
from pipeline.silver import generate


def test_depth_is_read_once_per_unchanged_file(tmp_path):
    files = SyntheticVideo(tmp_path)
    tmp_path.mkdir(exist_ok=True)
    np.savez_compressed(files.depth, depth=np.ones((2, 3, 4), np.float16))
    first = generate.load_depth(tmp_path)
    assert first.dtype == np.float32 and not first.flags.writeable
    assert generate.load_depth(tmp_path) is first  # shared by the next reader
    np.savez_compressed(files.depth, depth=np.full((3, 3, 4), 2, np.float16))  # a new render
    again = generate.load_depth(tmp_path)
    assert again.shape == (3, 3, 4) and float(again.max()) == 2.0
