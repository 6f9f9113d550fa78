"""The scan report opens in headless Chromium (Debian's) and every image in it loads."""

from __future__ import annotations

import functools
import http.server
import json
import re
import shutil
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from processing.export.preview import write_moving_light_preview
from processing.export.print_package import make_print_package
from processing.export.printer_profile import default_printer_profile
from processing.export.scan_report import LightDose, ReportExtras, RotationRow, write_scan_report
from processing.stitched_maps import write_stitched_maps

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# A same-origin wrapper page: loads the report in an iframe, then writes what
# every <img> did into its own DOM, which --dump-dom prints.
CHECKER = """<!DOCTYPE html><html><body><pre id="result">pending</pre>
<iframe id="r" src="report.html" style="width:1200px;height:900px"></iframe>
<script>
const frame = document.getElementById('r');
frame.addEventListener('load', () => {
  const doc = frame.contentDocument;
  const imgs = Array.from(doc.images);
  const wait = imgs.map(i => i.complete ? Promise.resolve() :
      new Promise(ok => { i.onload = ok; i.onerror = ok; }));
  Promise.all(wait).then(() => {
    const out = imgs.map(i => ({src: i.getAttribute('src'),
                                w: i.naturalWidth, h: i.naturalHeight}));
    const summary = {title: doc.title, images: out, h2: doc.querySelectorAll('h2').length};
    document.getElementById('result').textContent = 'RESULT' + JSON.stringify(summary) + 'END';
  });
});
</script></body></html>"""


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("report")
    yy, xx = np.mgrid[0:200, 0:300]
    color = np.stack([xx / 300, yy / 200, np.full(xx.shape, 0.3)], axis=-1)
    height = (200 + 150 * np.sin(xx / 15.0)).astype(np.float32)
    gloss = (yy / 200).astype(np.float32)
    normal = (np.abs(np.cos(xx / 15.0)) > 0.9).astype(np.uint8)
    zeros = np.zeros(xx.shape, dtype=np.uint8)
    write_stitched_maps(
        base / "maps",
        painting="browser test",
        pixel_mm=0.025,
        color_linear=np.round(color * 65535).astype(np.uint16),
        height_um=height,
        gloss=gloss,
        mask_normal=normal,
        mask_shadow=zeros,
        coverage=zeros + 1,
    )
    make_print_package(base / "maps", default_printer_profile(), base / "print")
    frames = write_moving_light_preview(base / "print", base / "preview", frames=6)
    return write_scan_report(
        base / "maps",
        base / "site",
        package=base / "print",
        preview=frames[-1],
        extras=ReportExtras(
            title="Browser test",
            dose=LightDose(lux_hours=0.5, led_on_s=30.0, projector_on_s=90.0),
            rotation=[RotationRow("I90 - I0", 0.1, 3.9)],
        ),
    )


@pytest.fixture
def served(report: Path) -> Iterator[str]:
    site = report.parent
    (site / "check.html").write_text(CHECKER, encoding="utf-8")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/check.html"
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_every_image_in_the_report_loads_in_headless_chromium(served: str, tmp_path: Path) -> None:
    assert CHROMIUM is not None
    result = subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=10000",
            "--dump-dom",
            served,
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    found = re.search(r"RESULT(.*?)END", result.stdout, re.S)
    assert found, f"report did not finish loading: {result.stdout[-500:]} {result.stderr[-500:]}"
    data = json.loads(found.group(1).replace("&quot;", '"'))
    assert data["title"] == "Browser test"
    assert data["h2"] >= 5
    names = {Path(i["src"]).name for i in data["images"]}
    assert {"color.png", "height.png", "gloss.png", "masks.png", "preview.png"} <= names
    for image in data["images"]:
        assert image["w"] > 0 and image["h"] > 0, f"{image['src']} did not load"
