"""Video input: containers and frame folders decode back to the rendered frames."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.errors import InputError
from vidfluid_cli.io.video import VideoWriter, iter_frames, probe_video
from vidfluid_cli.synthetic import make_clip, read_truth


# (container, mean abs error bound in grey levels / 255): lossless FFV1/PNG only lose the
# 8-bit quantisation and 4:2:0 chroma rounding; MJPEG and MPEG-4 are lossy codecs.
@pytest.mark.parametrize("container, bound", [("mkv", 0.6), ("folder", 0.6), ("avi", 3.0),
                                              ("mp4", 4.0)])
def test_decoded_frames_match_rendered(tmp_path, container, bound):
    clip = make_clip(tmp_path, "waves", rows=48, cols=64, frames=5, container=container, fps=30)
    truth = read_truth(clip)
    src = clip / ("frames" if container == "folder" else f"clip.{container}")
    info = probe_video(src, fps=None if container != "folder" else 30.0)
    assert (info.n_frames, info.rows, info.cols) == (5, 48, 64)
    assert info.fps == pytest.approx(30.0)
    frames = list(iter_frames(src))
    assert [f.index for f in frames] == list(range(5))
    for f in frames:
        assert f.grey.dtype == np.float32 and f.grey.shape == (48, 64)
        assert f.bgr.shape == (48, 64, 3) and f.bgr.dtype == np.uint8
        err = np.abs(f.grey - truth["intensity"][f.index]).mean() * 255
        assert err < bound, (container, f.index, err)


def test_frame_range_streams(tiny_waves):
    frames = list(iter_frames(tiny_waves / "clip.mkv", 2, 4))
    assert [f.index for f in frames] == [2, 3]
    full = list(iter_frames(tiny_waves / "clip.mkv"))
    np.testing.assert_array_equal(frames[0].grey, full[2].grey)


def test_fps_override(tiny_waves):
    assert probe_video(tiny_waves / "clip.mkv", fps=12.5).fps == 12.5


def _file(name, data):
    def make(folder):
        p = folder / name
        p.write_bytes(data)
        return p
    return make


def _empty_folder(folder):
    (folder / "frames").mkdir()
    return folder / "frames"


@pytest.mark.parametrize("make, needle", [
    (lambda p: p / "nothing.mp4", "no such file"),
    (_file("empty.mp4", b""), "empty file"),
    (_file("junk.mp4", b"\x00garbage" * 500), "junk.mp4"),
    (_empty_folder, "holds no frames"),
])
def test_bad_input(tmp_path, make, needle):
    with pytest.raises(InputError, match=needle):
        probe_video(make(tmp_path))


def test_truncated_video_is_an_error_or_fewer_frames(tiny_waves, tmp_path):
    data = (tiny_waves / "clip.mkv").read_bytes()
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[:200])
    try:
        info = probe_video(cut)
    except InputError as e:
        assert "cut.mkv" in str(e)
    else:
        assert info.n_frames < 6


def test_writer_leaves_nothing_on_failure(tmp_path):
    with pytest.raises(ValueError):
        with VideoWriter(tmp_path / "o.mp4", 25, (16, 8)) as w:
            w.write(np.zeros((8, 16, 3), np.uint8))
            w.write(np.zeros((9, 16, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_frame_folder_is_read_in_natural_order(tmp_path):
    """Unpadded numbering (f1 … f12) decodes in frame order, not lexicographic (f1, f10, f11…)."""
    import cv2
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(1, 13):
        img = np.full((8, 16), 10 * k, dtype=np.uint8)  # the grey level encodes the frame number
        cv2.imwrite(str(folder / f"f{k}.png"), img)
    frames = list(iter_frames(folder, 0, 12))
    levels = [int(round(float(f.grey.mean()) * 255)) for f in frames]
    assert levels == [10 * k for k in range(1, 13)]
