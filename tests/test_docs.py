"""The documentation site, tested as a reader would meet it.

One ``mkdocs build --strict`` per session (no broken link, reference or anchor; every page
generated from the code), then: every scenario has its page with its observation fields,
reward terms, parameters, version, GIF and still; a parameter or field added to a scenario
shows on its page with nothing else edited; the formulas are served by the site itself; the
README is a front page. A headless Chromium (Debian's ``chromium`` and ``chromium-driver``,
installed by ``.ci/run``) opens the home, a scenario page and the theory page, checks that the
GIF loads, that the formulas are typeset and that the console stays clean, and saves
screenshots under ``out/docs-screenshots/``.
"""

from __future__ import annotations

import dataclasses
import functools
import http.server
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

for _module in ("mkdocs", "material", "mkdocstrings", "mathjax"):
    pytest.importorskip(_module, reason="the docs extra is not installed: pip install -e '.[docs]'")

import swarm_marl  # noqa: E402
from swarm_marl.core._validate import check_real  # noqa: E402
from swarm_marl.scenarios import registry  # noqa: E402
from swarm_marl.scenarios.aggregation import Aggregation, AggregationParams  # noqa: E402
from swarm_marl.scenarios.base import ObsField  # noqa: E402
from tools.docs_site import rst  # noqa: E402
from tools.docs_site.markdown_ext import reindent_lists  # noqa: E402
from tools.docs_site.params import param_rows  # noqa: E402
from tools.docs_site.scenario_page import ScenarioDoc, scenario_markdown  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCREENSHOTS = ROOT / "out" / "docs-screenshots"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


@dataclasses.dataclass
class Site:
    path: Path
    log: str
    seconds: float

    def html(self, page: str) -> str:
        return (self.path / page / "index.html" if not page.endswith(".html")
                else self.path / page).read_text()


@pytest.fixture(scope="session")
def site(tmp_path_factory) -> Site:
    """The site built once for the session with ``mkdocs build --strict``."""
    out = tmp_path_factory.mktemp("site")
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1", "MPLBACKEND": "Agg"})
    log = proc.stdout + proc.stderr
    if proc.returncode:
        pytest.fail("mkdocs build --strict failed:\n" + log[-6000:], pytrace=False)
    return Site(out, log, time.perf_counter() - start)


# -- the build ------------------------------------------------------------------------------
def test_the_site_builds_strictly(site):
    assert "WARNING" not in site.log, site.log
    assert (site.path / "index.html").is_file()
    print(f"mkdocs build --strict: {site.seconds:.1f} s")


def test_every_scenario_has_its_page(site):
    home = site.html("")
    for name in swarm_marl.scenario_names():
        cls = swarm_marl.get_scenario(name)
        page = site.html(f"scenarios/{name}")
        assert f'href="scenarios/{name}/"' in home, f"{name} is missing from the navigation"
        env = swarm_marl.parallel_env(name)
        for field in env.observation_layout.fields:
            assert f"<code>{field.name}</code>" in page, (name, field.name)
        for term, weight in cls.Params.DEFAULT_REWARD_WEIGHTS.items():
            assert re.search(rf"<code>{term}</code></td>\s*<td>{weight:g}</td>", page), (name, term)
        for field in dataclasses.fields(cls.Params):
            assert f"<code>{field.name}</code>" in page, (name, field.name)
        assert f"Current version: <strong>v{cls.version}</strong>" in page
        from PIL import Image

        with Image.open(site.path / "scenarios" / "media" / f"{name}.gif") as gif:
            assert gif.n_frames > 10 and gif.width > 100, name
        with Image.open(site.path / "scenarios" / "media" / f"{name}_random.png") as still:
            assert still.width > 100
        assert f'src="../media/{name}.gif"' in page and f'src="../media/{name}_random.png"' in page


def test_the_generated_pages_hold_the_committed_card(site):
    card = (ROOT / "results" / "card" / "card.md").read_text()
    aggregate = re.search(r"^\| algorithm/model \|.*?(?=\n\n)", card, flags=re.M | re.S).group(0)
    first_row = aggregate.splitlines()[2].split("|")[1].strip()
    for page in ("", "card", "card/committed"):
        assert first_row in site.html(page), page
    for plot in (ROOT / "results" / "card" / "plots").glob("*.png"):
        assert (site.path / "card" / "plots" / plot.name).is_file()


def test_formulas_are_served_by_the_site(site):
    theory = site.html("theory")
    assert theory.count('class="arithmatex"') >= 15
    assert (site.path / "assets" / "mathjax" / "tex-svg-full.js").stat().st_size > 1_000_000
    for html in site.path.rglob("*.html"):
        text = html.read_text()
        for url in re.findall(r'<(?:script|link|img)[^>]+(?:src|href)="([^"]+)"', text):
            assert "://" not in url and not url.startswith("//"), (html, url)


# -- pages follow the code ------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _ProbeParams(AggregationParams):
    """Parameters of a scenario that exists only in this test.

    Args:
        probe_gain: a gain the docs have never heard of (> 0).
    """

    probe_gain: float = 2.5

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "probe_gain", check_real("probe_gain", self.probe_gain, low=0.0,
                                                          low_open=True))


class _Probe(Aggregation):
    name = "docs_probe"
    version = 3
    Params = _ProbeParams

    def extra_fields(self):
        return [ObsField("probe_signal", (1,), 0.0, 4.0, "a field the docs have never heard of")]

    def observe_extra(self, state, graph):
        import numpy as np

        return {"probe_signal": np.zeros(state.pos.shape[:2] + (1,))}


def test_a_new_parameter_and_field_reach_the_page_with_nothing_else_edited():
    registry.register(_Probe)
    try:
        page = scenario_markdown("docs_probe")
    finally:
        registry._REGISTRY.pop("docs_probe")
    assert "| `probe_gain` | `2.5` | real in (0, ∞) | a gain the docs have never heard of (> 0). |" in page
    assert re.search(r"\| `probe_signal` \| \(1,\) \|  \| \(1,\) in \[0, 4\], \[2:3\] \| a field the "
                     r"docs have never heard of \|", page), page
    assert "Current version: **v3**" in page


def test_every_reward_term_is_described_with_the_weight_the_code_uses():
    for name in swarm_marl.scenario_names():
        described = ScenarioDoc(name).reward_descriptions()
        weights = swarm_marl.get_scenario(name).Params.DEFAULT_REWARD_WEIGHTS
        for term, weight in weights.items():
            assert term in described, f"{name}: reward term {term!r} has no description"
            assert float(described[term][0]) == weight, (name, term, described[term][0], weight)
            assert described[term][1].strip(), (name, term)


def test_every_parameter_is_documented():
    for name in swarm_marl.scenario_names():
        for row in param_rows(swarm_marl.get_scenario(name).Params):
            assert row.meaning, f"{name}: parameter {row.name!r} has no entry in an Args: docstring"


def test_rst_tables_and_two_space_lists_convert():
    table = rst.to_markdown("""\
=====  =====================
block  meaning
=====  =====================
``a``  first line
       and its continuation
``b``  pipe ``x | y`` | bar
=====  =====================""")
    assert table.splitlines() == [
        "| block | meaning |", "|---|---|", "| `a` | first line and its continuation |",
        "| `b` | pipe `x | y` \\| bar |"]
    lines = ["* item", "  more", "", "  second paragraph", "  ```", "  code", "  ```", "text", "  kept"]
    assert reindent_lists(lines) == ["* item", "    more", "", "    second paragraph", "    ```",
                                     "    code", "    ```", "text", "  kept"]


# -- the README ----------------------------------------------------------------------------
def _fenced_blocks(text: str) -> list[str]:
    return [m.group(1).strip() for m in re.finditer(r"```[a-z]*\n(.*?)```", text, flags=re.S)]


def test_the_readme_is_a_front_page(site):
    readme = (ROOT / "README.md").read_text()
    lines = readme.splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines"
    rows = 0
    for line in lines + [""]:
        rows = rows + 1 if line.startswith("|") else 0
        assert rows <= 20, "a README table longer than a screen"
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme):
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to a missing {target}"
    from tools.docs_site.hooks import card_headline

    table = next(b for b in rst.paragraphs(card_headline()) if b.startswith("|"))
    assert table in readme, "the README's headline table is not the committed card's"
    docs = "\n".join(p.read_text() for p in site.path.rglob("*.html"))
    import html as html_lib

    shown = html_lib.unescape(re.sub(r"<[^>]+>", "", docs))
    for block in _fenced_blocks(readme):
        for line in block.splitlines():
            assert line.strip() in shown, f"the README's {line.strip()!r} is not on the site"


# -- a real browser -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        pytest.skip("no headless Chromium here (apt-get install chromium chromium-driver; "
                    ".ci/run installs both)")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,1400"):
        opts.add_argument(arg)
    opts.binary_location = CHROMIUM
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def served(site):
    """The built site over HTTP on the loopback interface (as a reader's browser gets it)."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             functools.partial(Quiet, directory=str(site.path)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()


def _open(driver, url: str, wait_math: bool = False) -> None:
    driver.get(url)
    deadline = time.monotonic() + 30
    while driver.execute_script("return document.readyState") != "complete":
        assert time.monotonic() < deadline, f"{url} did not finish loading"
        time.sleep(0.1)
    if wait_math:
        driver.set_script_timeout(30)
        driver.execute_async_script(
            "const done = arguments[0];"
            "(window.MathJax && MathJax.startup ? MathJax.startup.promise : Promise.reject('no MathJax'))"
            ".then(() => done(true), e => done(String(e)));")


def _console_errors(driver) -> list[str]:
    return [e["message"] for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]


def _shot(driver, name: str) -> None:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(SCREENSHOTS / f"{name}.png"))


def test_a_browser_sees_the_home_and_a_scenario_page(browser, served):
    for page, shot in (("", "home"), ("scenarios/aggregation/", "scenario_aggregation")):
        _open(browser, served + page)
        widths = browser.execute_script(
            "return Array.from(document.images)"
            ".map(i => [i.getAttribute('src'), i.complete ? i.naturalWidth : 0])")
        gifs = [w for src, w in widths if src.endswith(".gif")]
        assert gifs and all(w > 0 for w in gifs), (page, widths)
        assert all(w > 0 for _, w in widths), (page, widths)
        _shot(browser, shot)
        assert not _console_errors(browser), (page, _console_errors(browser))


def test_a_browser_sees_the_theory_typeset(browser, served):
    _open(browser, served + "theory/", wait_math=True)
    rendered = browser.execute_script("return document.querySelectorAll('mjx-container svg').length")
    assert rendered >= 15, rendered
    text = browser.execute_script("return document.body.innerText")
    assert "$$" not in text and "\\frac" not in text, "raw TeX left on the page"
    browser.execute_script("document.querySelector('mjx-container').scrollIntoView({block: 'center'})")
    _shot(browser, "theory")
    assert not _console_errors(browser), _console_errors(browser)
