"""Open a report in headless Chromium (Debian's `chromium`) and check it on the live DOM.

`check_page(html_path)` copies the page, appends a script that runs after the load event and writes its
findings into the DOM, runs `chromium --headless --dump-dom` at an 800 x 900 viewport with the console
on stderr, and returns a dict: console errors, images not decoded or blank, elements wider than the
viewport (outside a horizontal scroll container), and whether the first screen holds the accounting
line and the table of means.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

WIDTH, HEIGHT = 800, 900

#: first in the page: collects console.error / console.warn calls and uncaught errors
HOOK_JS = r"""<script>
window.__uqdrill_console = [];
(function () {
  ['error', 'warn'].forEach(function (lvl) {
    var orig = console[lvl];
    console[lvl] = function () {
      window.__uqdrill_console.push(lvl + ': ' + Array.prototype.join.call(arguments, ' '));
      return orig.apply(console, arguments);
    };
  });
  window.addEventListener('error', function (e) {
    window.__uqdrill_console.push('uncaught: ' + (e.message || (e.target && (e.target.src || e.target.tagName))));
  }, true);
})();
</script>"""

CHECK_JS = r"""
<script>
window.addEventListener('load', function () {
  var out = {images: [], blank: [], wide: [], first_screen: {}};
  var imgs = Array.prototype.slice.call(document.images);
  imgs.forEach(function (img, i) {
    var ok = img.complete && img.naturalWidth > 0;
    out.images.push({i: i, alt: img.alt, ok: ok, w: img.naturalWidth, h: img.naturalHeight});
    if (!ok) return;
    var c = document.createElement('canvas');
    c.width = Math.min(img.naturalWidth, 400); c.height = Math.min(img.naturalHeight, 400);
    var g = c.getContext('2d');
    g.drawImage(img, 0, 0, c.width, c.height);
    var d = g.getImageData(0, 0, c.width, c.height).data, first = [d[0], d[1], d[2]], differ = 0;
    for (var k = 0; k < d.length; k += 4) {
      if (Math.abs(d[k] - first[0]) + Math.abs(d[k + 1] - first[1]) + Math.abs(d[k + 2] - first[2]) > 30) differ++;
    }
    if (differ < 0.002 * c.width * c.height) out.blank.push(img.alt || ('image ' + i));
  });
  var vw = window.innerWidth;
  function scrolls(el) {
    for (var p = el.parentElement; p; p = p.parentElement) {
      var ox = getComputedStyle(p).overflowX;
      if ((ox === 'auto' || ox === 'scroll') && p.getBoundingClientRect().right <= vw + 1) return true;
    }
    return false;
  }
  Array.prototype.slice.call(document.body.querySelectorAll('*')).forEach(function (el) {
    var r = el.getBoundingClientRect();
    if (r.width > 0 && r.right > vw + 1 && !scrolls(el)) out.wide.push(el.tagName + (el.id ? '#' + el.id : '') + ' ' + Math.round(r.right));
  });
  out.console = window.__uqdrill_console || [];
  out.page_width = document.documentElement.scrollWidth;
  out.viewport = [vw, window.innerHeight];
  function onFirst(sel) {
    var el = document.querySelector(sel);
    if (!el) return null;
    var r = el.getBoundingClientRect();
    return r.top >= 0 && r.top < window.innerHeight;
  }
  out.first_screen.accounting = onFirst('#accounting-line');
  out.first_screen.means = onFirst('table.answer td.mean');
  out.first_screen.text = (document.querySelector('#answer') || document.body).innerText.slice(0, 2000);
  var pre = document.createElement('pre');
  pre.id = 'uqdrill-browser-check';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>
"""


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def require_chromium() -> str:
    """The browser's path; under CI=true a missing browser fails the test, elsewhere it is skipped."""
    p = chromium()
    if p is None:
        msg = "headless Chromium not found (Debian: apt-get install chromium; .ci/run installs it)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(msg + " and CI=true")
        pytest.skip(msg)
    return p


def check_page(html_path: str | Path, timeout: float = 60.0) -> dict:
    exe = require_chromium()
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "page.html"
        text = Path(html_path).read_text(encoding="utf-8")
        text = re.sub(r"(<head[^>]*>)", lambda m: m.group(1) + HOOK_JS, text, count=1) if "<head" in text \
            else HOOK_JS + text
        page.write_text(text.replace("</body>", CHECK_JS + "</body>"), encoding="utf-8")
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-dev-shm-usage", f"--user-data-dir={tmp}/profile", "--enable-logging=stderr", "--v=0",
               f"--window-size={WIDTH},{HEIGHT}", "--virtual-time-budget=10000", "--dump-dom", page.as_uri()]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    m = re.search(r'<pre id="uqdrill-browser-check">(.*?)</pre>', r.stdout, re.S)
    if not m:
        raise AssertionError(f"the check script did not run (exit {r.returncode}): {r.stderr[-2000:]}")
    import html as _html

    out = json.loads(_html.unescape(m.group(1)))
    # the page's console.error / console.warn / uncaught errors (hooked), and any "Uncaught" the browser logs
    out["console_errors"] = list(out.get("console", [])) + [ln for ln in r.stderr.splitlines()
                                                            if "CONSOLE" in ln and "Uncaught" in ln]
    return out


def problems(res: dict) -> list[str]:
    """What is wrong with a checked page ([] if nothing)."""
    p = []
    p += [f"console: {e}" for e in res["console_errors"]]
    p += [f"figure not decoded: {i['alt']}" for i in res["images"] if not i["ok"]]
    p += [f"figure blank: {b}" for b in res["blank"]]
    p += [f"wider than {WIDTH} px: {w}" for w in res["wide"][:10]]
    if res["page_width"] > res["viewport"][0] + 1:
        p.append(f"page scrolls sideways: {res['page_width']} px")
    if not res["first_screen"]["accounting"]:
        p.append("the accounting is not on the first screen")
    if not res["first_screen"]["means"]:
        p.append("the means are not on the first screen")
    return p
