"""visrep report --html: one self-contained page (inlined PNGs, no script, no network), checked as text and
in a real headless Chromium (no console errors, the figures visible in its screenshot)."""

import base64
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from report_helpers import fake_run
from visrep import cli

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.fixture
def page(tmp_path):
    """A report page over 2 methods × 2 seeds, one run with a snapshot strip and an evaluation video."""
    for seed in (1, 2):
        fake_run(tmp_path / "runs", "sac", seed, [0.0, 100.0 * seed, 300.0], task="fake")
        fake_run(tmp_path / "runs", "drqv2", seed, [0.0, 200.0, 400.0 + seed], task="fake", augment="none")
    run = tmp_path / "runs" / "sac-shift" / "seed1" / "fake"
    _strip(run / "snapshots.png")  # as `visrep snapshots RUN` leaves it
    (run / "videos").mkdir()
    (run / "videos" / "eval_0000000200.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    out = tmp_path / "report"
    assert cli.main(["report", str(tmp_path / "runs"), "--out", str(out), "--html", str(out / "html"),
                     "--reps", "200", "--title", "two methods"]) == 0
    return out / "html" / "index.html"


def _strip(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.imsave(path, np.linspace(0, 1, 64 * 16).reshape(16, 64), cmap="viridis")


def test_page_inlines_every_image_and_fetches_nothing(page):
    text = page.read_text()
    sources = re.findall(r'<img[^>]* src="([^"]+)"', text)
    assert len(sources) >= 5, len(sources)  # curves, 3+ statistics figures, the run's snapshot strip
    for src in sources:
        assert src.startswith("data:image/png;base64,"), src[:60]
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<script" not in text and "<link" not in text and "http://" not in text and "https://" not in text
    video = re.findall(r'<video[^>]* src="([^"]+)"', text)
    assert len(video) == 1 and (page.parent / video[0]).resolve().is_file()  # linked relatively
    assert text.count("<table>") >= 3  # final returns, the statistics, P(improvement)
    assert "two methods" in text and "sac-shift/conv" in text and "IQM" in text


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get install chromium)")
def test_page_renders_in_headless_chromium_without_console_errors(page, tmp_path):
    shot = tmp_path / "shot.png"
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--log-level=0",
               "--window-size=1100,2400", f"--screenshot={shot}", page.resolve().as_uri()]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "HOME": str(tmp_path)})
    assert shot.is_file(), done.stderr[-2000:]
    console = [line for line in done.stderr.splitlines() if "CONSOLE" in line]
    assert not console, console
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    colourful = (pixels.max(-1) - pixels.min(-1)) > 0.05  # text is grey; only the figures are in colour
    assert colourful.mean() > 0.005, f"only {colourful.mean():.2%} coloured pixels: the figures did not show"
