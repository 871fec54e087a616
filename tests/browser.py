"""Render a page in headless Chromium (Debian's ``chromium``) and read back what the browser laid out.

A copy of the page gets a small script that, once everything has loaded, writes each section's
rendered height and each image's decoded size into the DOM; ``--dump-dom`` returns that DOM. So a test
asserts what a reader would see (images that decode, sections that take space), not only the markup.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

PROBE = """<script>
window.addEventListener('load', () => {
  const out = {
    sections: [...document.querySelectorAll('section')].map(s => ({id: s.id, height: s.getBoundingClientRect().height})),
    images: [...document.images].map(i => ({id: i.id, alt: i.alt, width: i.naturalWidth, height: i.naturalHeight,
                                           shown: i.getBoundingClientRect().width})),
  };
  const pre = document.createElement('pre');
  pre.id = 'render-check';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        if os.environ.get("FORGE_SKIP_BROWSER") == "1":
            pytest.skip("FORGE_SKIP_BROWSER=1 and no chromium")
        pytest.fail("Debian's chromium is needed for the page tests: apt-get install chromium "
                    "(scripts/setup-and-test installs it when run as root), or set FORGE_SKIP_BROWSER=1")
    return path


def _flags(tmp: Path) -> list[str]:
    return ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars",
            f"--user-data-dir={tmp / 'chromium-profile'}"]


def render(page: Path, tmp: Path, screenshot: Path | None = None) -> dict:
    """Section heights and image sizes of ``page`` as Chromium rendered it (and a screenshot if asked)."""
    exe = chromium()
    probe = page.with_name(page.stem + ".probe.html")
    probe.write_text(page.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"), encoding="utf-8")
    try:
        done = subprocess.run([exe, *_flags(tmp), "--virtual-time-budget=15000", "--dump-dom", probe.as_uri()],
                              capture_output=True, text=True, timeout=120)
        if screenshot is not None:
            subprocess.run([exe, *_flags(tmp), "--window-size=1200,3000", f"--screenshot={screenshot}", page.as_uri()],
                           capture_output=True, timeout=120)
    finally:
        probe.unlink(missing_ok=True)
    m = re.search(r'<pre id="render-check">(.*?)</pre>', done.stdout, re.S)
    assert m, f"chromium rendered no probe output (rc {done.returncode}): {done.stderr[-2000:]}"
    import html

    return json.loads(html.unescape(m.group(1)))
