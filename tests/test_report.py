"""``slamkit report DIR``: one self-contained HTML page of a compare folder, checked as parsed
HTML and as a real headless browser renders it."""

from __future__ import annotations

import base64
import html.parser
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

from slamkit.errors import SlamkitError
from slamkit.evaluation import KEY_FIELDS
from slamkit.experiments.compare import CompareConfig, run_compare
from slamkit.experiments.report import render_report, write_report

METHODS = ("dead-reckoning", "ekf")


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    cfg = CompareConfig(
        dataset="sim-pythonrobotics", methods=METHODS, runs=2, seed=1, steps=40, workers=1
    )
    run_compare(cfg, out, command="slamkit compare --dataset sim-pythonrobotics --runs 2")
    return out


class _Page(html.parser.HTMLParser):
    """The parts of the page the tests look at."""

    def __init__(self) -> None:
        super().__init__()
        self.metric_rows: list[str] = []
        self.header: list[str] = []
        self.images: list[dict[str, str]] = []
        self.tags: set[str] = set()
        self.links: list[str] = []
        self._in_th = False

    def handle_starttag(self, tag, attrs):
        a = {k: v or "" for k, v in attrs}
        self.tags.add(tag)
        if tag == "tr" and "data-metric" in a:
            self.metric_rows.append(a["data-metric"])
        if tag == "img":
            self.images.append(a)
        if tag == "th":
            self._in_th = True
        for key in ("href", "src"):
            if key in a:
                self.links.append(a[key])

    def handle_endtag(self, tag):
        if tag == "th":
            self._in_th = False

    def handle_data(self, data):
        if self._in_th:
            self.header.append(data.strip())


def test_the_page_holds_the_table_figures_configs_and_provenance(folder):
    path = write_report(folder)
    assert path == folder / "report.html"
    text = path.read_text()
    page = _Page()
    page.feed(text)
    assert page.header[:3] == ["metric", *METHODS]
    assert page.metric_rows == ["runs ok", *KEY_FIELDS]
    figures = sorted((folder / "figures").glob("*.png"))
    assert len(figures) >= 5 and len(page.images) == len(figures)
    embedded = {img["alt"]: base64.b64decode(img["src"].split(",", 1)[1]) for img in page.images}
    assert embedded == {p.stem: p.read_bytes() for p in figures}
    assert "script" not in page.tags  # plain HTML: nothing to run
    assert all(link.startswith("data:image/png;base64,") for link in page.links)  # nothing beside
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["provenance"]["fingerprint"] in text
    assert "slamkit compare --dataset sim-pythonrobotics --runs 2" in text
    for name in ("numpy", "gtsam", "python", summary["revision"]):
        assert name in text
    sweep = json.loads((folder / "sweep.json").read_text())
    for method in METHODS:  # each configuration, as JSON
        conf = json.dumps(sweep["configs"][method], indent=2, sort_keys=True)
        assert conf.replace('"', "&quot;") in text
    assert "✓ inside" in text or "✗ outside" in text  # the ANEES over the two runs, marked


def test_a_page_says_when_results_csv_changed_after_the_summary(folder, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    with (copy / "results.csv").open("a") as f:
        f.write("\n")
    assert "results.csv has changed since summary.json" in render_report(copy)
    assert "has changed" not in render_report(folder)


def test_a_folder_without_a_summary_is_refused(tmp_path):
    with pytest.raises(SlamkitError, match="not a `slamkit compare` folder"):
        write_report(tmp_path)


#: Flags that let Debian's Chromium run headless as root on a machine without a network.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

#: Added to a copy of the page (the page itself has no script): once everything has loaded, it
#: writes how many images there are and how many decoded to a picture into the DOM.
_PROBE = (
    "<script>window.addEventListener('load', () => { const all = [...document.images]; "
    "document.body.setAttribute('data-images', all.length + ':' + "
    "all.filter(i => i.complete && i.naturalWidth > 0).length); });</script>"
)


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium) to render the page")
    return exe


def _browse(exe: str, *args: str) -> subprocess.CompletedProcess[str]:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=180,
        )


def test_a_headless_browser_renders_the_table_and_every_image(folder, tmp_path):
    exe = _chromium()
    page = tmp_path / "probe.html"
    page.write_text(write_report(folder).read_text().replace("</body>", _PROBE + "</body>"))
    done = _browse(exe, "--virtual-time-budget=10000", "--dump-dom", page.as_uri())
    assert done.returncode == 0, done.stderr[-2000:]
    dom = done.stdout
    n = len(list((folder / "figures").glob("*.png")))
    assert f'data-images="{n}:{n}"' in dom, re.findall(r'data-images="[^"]*"', dom)
    rows = re.findall(r'<tr data-metric="([^"]+)">', dom)
    assert rows == ["runs ok", *KEY_FIELDS]


def test_a_headless_browser_screenshot_of_the_page_is_not_blank(folder, tmp_path):
    exe = _chromium()
    import matplotlib.image as mpimg

    shot = tmp_path / "page.png"
    uri = write_report(folder).as_uri()
    done = _browse(exe, "--window-size=1100,1400", f"--screenshot={shot}", uri)
    assert done.returncode == 0 and shot.exists(), done.stderr[-2000:]
    pixels = mpimg.imread(shot)[..., :3]
    dark = (pixels.mean(axis=-1) < 0.5).mean()  # text, table rules, plotted lines
    colour = (pixels.std(axis=-1) > 0.15).mean()  # the figures' coloured curves and markers
    assert 0.005 < dark < 0.5 and colour > 0.0005, (dark, colour)
