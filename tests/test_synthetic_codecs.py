"""Synthetic clips through H.264 and MPEG-4 at chosen bitrates (the ffmpeg program; issue 15,
item 3). The tests that encode skip where ffmpeg is not installed; ``make test`` needs none."""
from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest

from conftest import assert_one_line_error
from vidfluid_cli.config import load_config
from vidfluid_cli.errors import InputError
from vidfluid_cli.stages.reconstruct import run
from vidfluid_cli.synthetic import encode, make_clip, read_truth

needs_ffmpeg = pytest.mark.skipif(not encode.ffmpeg_available(),
                                  reason="the ffmpeg program is not installed "
                                         "(apt-get install ffmpeg)")


def _corr(recon, truth):
    with h5py.File(recon) as f:
        h = f["height"][()]
    eta = truth["height"] - truth["height"].mean(axis=(1, 2), keepdims=True)
    return float(np.median([np.corrcoef(h[k].ravel(), eta[k].ravel())[0, 1]
                            for k in range(len(h))]))


@needs_ffmpeg
@pytest.mark.parametrize("codec,fourccs", [("h264", {"avc1", "h264", "H264"}),
                                           ("mpeg4", {"FMP4", "mp4v", "MP4V", "XVID"})])
def test_codec_and_bitrate_are_what_was_asked_and_reconstruct_reads_them(codec, fourccs,
                                                                         tmp_path):
    sizes, corrs = [], []
    for kbps in (30, 1000):
        clip = make_clip(tmp_path / f"{codec}{kbps}", "waves", rows=80, cols=96, frames=6,
                         container="mp4", codec=codec, bitrate_kbps=kbps)
        video = clip / "clip.mp4"
        cap = cv2.VideoCapture(str(video))
        fcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode(errors="replace")
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        assert fcc in fourccs and n == 6
        assert not (clip / ".frames.tmp").exists()
        assert read_truth(clip)["params"]["codec"] == codec
        sizes.append(video.stat().st_size)
        cfg = load_config(clip / "config.yaml", {"scene.albedo": 0.7})
        run(video, tmp_path / f"r{kbps}.h5", cfg)
        corrs.append(_corr(tmp_path / f"r{kbps}.h5", read_truth(clip)))
    # the bitrate is honoured: x264 spends what it is given; the MPEG-4 encoder stops at its
    # finest quantiser (2) on these smooth frames, so more bitrate cannot make it bigger
    if codec == "h264":
        assert sizes[1] > 3 * sizes[0]
    else:
        assert sizes[1] >= sizes[0]
    assert corrs[1] >= 0.85 and corrs[1] >= corrs[0] - 0.02


def test_codec_without_ffmpeg_is_refused_before_rendering(tmp_path, monkeypatch):
    monkeypatch.setattr(encode.shutil, "which", lambda name: None)
    with pytest.raises(InputError, match="needs the ffmpeg program"):
        make_clip(tmp_path / "c", "waves", rows=16, cols=16, frames=2, container="mp4",
                  codec="h264")
    assert not (tmp_path / "c" / "truth.h5").exists()


@pytest.mark.parametrize("kw,needle", [(dict(codec="h264", container="folder"), "container"),
                                       (dict(codec="vp9"), "expected one of"),
                                       (dict(bitrate_kbps=100.0), "needs a codec")])
def test_bad_codec_arguments_are_one_line_errors(kw, needle, tmp_path):
    with pytest.raises(InputError, match=needle):
        make_clip(tmp_path / "c", "waves", rows=16, cols=16, frames=2, **kw)


def test_synth_cli_refuses_a_bitrate_without_codec(tmp_path, invoke):
    r = invoke("synth", tmp_path / "c", "--preset", "tiny", "--bitrate", "100")
    assert_one_line_error(r, "needs a codec")
