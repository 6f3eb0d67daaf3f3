"""report.html: report.md as one self-contained page, checked in a real browser."""

import base64
import re
import shutil
import subprocess

import pytest
from PIL import Image

from flymimic.common.html_report import write_html_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
HEADLESS = ["--headless=new", "--no-sandbox", "--disable-gpu"]


@pytest.fixture
def report(tmp_path):
    (tmp_path / "figures").mkdir()
    Image.new("RGB", (40, 30), (200, 30, 30)).save(tmp_path / "figures" / "a.png")
    md = tmp_path / "report.md"
    md.write_text(
        "# A benchmark\n\n| model | success |\n|---|---:|\n| cfc | 95% |\n\n"
        '![stress test](figures/a.png)\n\n```json\n{"seed": 0}\n```\n'
    )
    return md


def test_the_page_embeds_every_figure_and_renders_the_tables(report):
    page = write_html_report(report).read_text()
    assert "<table>" in page and "<td>cfc</td>" in page and "<title>A benchmark</title>" in page
    sources = re.findall(r'<img[^>]*src="([^"]+)"', page)
    assert len(sources) == 1 and sources[0].startswith("data:image/png;base64,")
    embedded = base64.b64decode(sources[0].split(",", 1)[1])
    assert embedded == (report.parent / "figures" / "a.png").read_bytes()


def test_a_figure_the_report_names_but_the_folder_lacks_is_an_error(report):
    (report.parent / "figures" / "a.png").unlink()
    with pytest.raises(FileNotFoundError, match="image figures/a.png not found"):
        write_html_report(report)
    assert not report.with_suffix(".html").exists()


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is installed by `make`")
def test_the_page_opens_in_chromium_with_every_image_loaded_and_no_console_error(report, tmp_path):
    page = write_html_report(report)
    moved = tmp_path / "elsewhere" / "report.html"  # no run folder beside it
    moved.parent.mkdir()
    probe = page.read_text().replace(
        "</body>",
        "<script>window.addEventListener('load', () => { document.body.dataset.loaded = "
        "[...document.images].every(i => i.complete && i.naturalWidth > 0) })</script></body>",
    )
    moved.write_text(probe)
    run = subprocess.run(
        [CHROMIUM, *HEADLESS, "--enable-logging=stderr", "--v=0", "--dump-dom", moved.as_uri()],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert 'data-loaded="true"' in run.stdout, run.stdout[-500:]
    assert "CONSOLE" not in run.stderr, [
        line for line in run.stderr.splitlines() if "CONSOLE" in line
    ]
    shot = tmp_path / "shot.png"
    subprocess.run(
        [CHROMIUM, *HEADLESS, f"--screenshot={shot}", "--window-size=800,600", moved.as_uri()],
        capture_output=True,
        timeout=60,
    )
    colours = Image.open(shot).convert("RGB").getcolors(maxcolors=1 << 16)
    assert colours is None or len(colours) > 10  # text, table and figure drawn, not blank
