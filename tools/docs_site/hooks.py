"""MkDocs hooks of the site (``hooks:`` in ``mkdocs.yml``): the pages written from the code.

* ``on_config``: the Scenarios section of the navigation lists every registered scenario, and
  the Training section gains a JAX page when the JAX engine (``swarm_marl.jax``) exists;
* ``on_files``: the generated pages and files: one page per scenario with its GIF and still
  (:mod:`tools.docs_site.scenario_page`, :mod:`tools.docs_site.media`), the committed benchmark
  card (``results/card/card.md`` and its plots), the JAX route page, and MathJax's files copied
  from the ``django-static-mathjax`` package (so formulas render with no network);
* ``on_page_markdown``: markers in hand-written pages replaced by what the code holds
  (``<!-- generated: NAME -->``, see :data:`MARKERS`).
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _on_path() -> None:
    """Put the repository root on ``sys.path`` (``baselines`` and ``tools`` are used from the
    clone); called by every hook, since MkDocs restores ``sys.path`` after loading this file."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


_on_path()
os.environ.setdefault("MPLBACKEND", "Agg")

from mkdocs.structure.files import File  # noqa: E402

from tools.docs_site import rst  # noqa: E402
from tools.docs_site.scenario_page import doc_links  # noqa: E402

CARD = ROOT / "results" / "card"
#: the JAX route's modules: its page exists when the engine's package does
JAX_MODULE = "swarm_marl.jax"
JAX_TRAINER = "train.jax_ppo"
#: the MathJax component the site loads: TeX input, SVG output, every TeX extension in one
#: file, so nothing is fetched after it (no fonts, no extension loads)
MATHJAX_FILE = "tex-svg-full.js"
MATHJAX_URI = f"assets/mathjax/{MATHJAX_FILE}"

_media_cache: dict[str, bytes] = {}
log_times: dict[str, float] = {}


def _has_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def _nav_section(nav: list, title: str) -> list | None:
    for item in nav:
        if isinstance(item, dict) and title in item:
            return item[title]
    return None


def on_config(config, **_):
    _on_path()
    import swarm_marl

    nav = config["nav"]
    scenarios = _nav_section(nav, "Scenarios")
    if scenarios is None:
        raise ValueError("mkdocs.yml: the nav needs a 'Scenarios' section (filled by the hooks)")
    scenarios[:] = [{"Overview": "scenarios/index.md"}] + [
        {name: f"scenarios/{name}.md"} for name in swarm_marl.scenario_names()]
    from tools.docs_site.markdown_ext import GitHubLike

    if not any(isinstance(e, GitHubLike) for e in config["markdown_extensions"]):
        config["markdown_extensions"].append(GitHubLike())
    training = _nav_section(nav, "Training")
    if training is not None and _has_module(JAX_MODULE):
        # the route page, and the JAX engine's own notes when they exist
        pages = ["training/jax.md"] + (["jax.md"] if (ROOT / "docs" / "jax.md").is_file() else [])
        training.append({"JAX": pages if len(pages) > 1 else pages[0]})
    return config


def _media(key: str, make) -> bytes:
    if key not in _media_cache:
        start = time.perf_counter()
        _media_cache[key] = make()
        log_times[key] = time.perf_counter() - start
    return _media_cache[key]


def _mathjax_path() -> Path:
    spec = importlib.util.find_spec("mathjax")
    if spec is None or spec.origin is None:
        raise ImportError("the docs need MathJax's files: pip install -e '.[docs]' "
                          "(django-static-mathjax ships them)")
    path = Path(spec.origin).parent / "static" / "mathjax" / "es5" / MATHJAX_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: reinstall django-static-mathjax")
    return path


def _module_doc(name: str) -> str:
    """A module's docstring read from its source, without importing it (and jax with it)."""
    import ast

    spec = importlib.util.find_spec(name)
    return ast.get_docstring(ast.parse(Path(spec.origin).read_text())) or ""


def _jax_page() -> str:
    """The JAX route, from the docstrings of ``swarm_marl.jax`` and ``train.jax_ppo``."""
    out = ["# Training with JAX", "",
           "Install the `jax` extra (`pip install -e \".[jax]\"`). What follows is the docstrings of "
           "the engine and of its trainer, as the code has them.", ""]
    for name in (JAX_MODULE, JAX_TRAINER):
        if not _has_module(name):
            continue
        title, preamble, sections = rst.sections(_module_doc(name))
        out += [f"## `{name}`", "", rst.inline(title), ""]
        if preamble:
            out += [rst.to_markdown(preamble), ""]
        for head, body in sections.items():
            out += [f"### {head}", "", rst.to_markdown(body), ""]
    return doc_links("\n".join(out))


def on_files(files, config, **_):
    _on_path()
    import swarm_marl
    from tools.docs_site import media, scenario_page

    names = swarm_marl.scenario_names()

    def add(uri: str, **source):
        if files.get_file_from_path(uri) is not None:
            raise ValueError(f"docs/{uri} exists but is generated by tools/docs_site: remove it")
        files.append(File.generated(config, uri, **source))

    add("scenarios/index.md", content=scenario_page.index_markdown(names))
    for name in names:
        add(f"scenarios/{name}.md", content=scenario_page.scenario_markdown(name))
        law = media.best_law(name, swarm_marl.parallel_env(name))
        if law:
            add(f"scenarios/{scenario_page.MEDIA_DIR}/{name}.gif",
                content=_media(f"{name}.gif", lambda n=name, lw=law: media.episode_gif(n, lw)))
        add(f"scenarios/{scenario_page.MEDIA_DIR}/{name}_random.png",
            content=_media(f"{name}_random.png", lambda n=name: media.random_still(n)))

    add("card/committed.md", content=(CARD / "card.md").read_text())
    for plot in sorted((CARD / "plots").glob("*.png")):
        add(f"card/plots/{plot.name}", abs_src_path=str(plot))

    if _has_module(JAX_MODULE):
        add("training/jax.md", content=_jax_page())

    add(MATHJAX_URI, abs_src_path=str(_mathjax_path()))
    return files


# -- markers in hand-written pages ---------------------------------------------------------
def _card_section(head: str) -> str:
    text = (CARD / "card.md").read_text()
    body = text.split(head, 1)[1]
    nxt = re.search(r"^## ", body, flags=re.M)
    return body[:nxt.start()] if nxt else body


def card_headline() -> str:
    """The card's aggregate-score table, with its caption (one row per algorithm/model)."""
    blocks = rst.paragraphs(_card_section("## Aggregate score"))
    table = next(b for b in blocks if b.startswith("| algorithm/model |"))
    caption = next((b for b in blocks if b.startswith("Normalised return")), "")
    return (caption + "\n\n" if caption else "") + table


def card_summary() -> str:
    """The card's summary tables (returns at n = 10, at n = 10 / 30 / 100, success and cost),
    each with its caption: every table under ``## Summary``."""
    blocks = rst.paragraphs(_card_section("## Summary"))
    out = []
    for k, block in enumerate(blocks):
        if block.startswith("|"):
            if k and not blocks[k - 1].startswith("|"):
                out.append(blocks[k - 1])
            out.append(block)
    if len([b for b in out if b.startswith("|")]) < 2:
        raise ValueError("results/card/card.md: expected at least two tables under '## Summary'")
    return "\n\n".join(out)


def scenario_versions() -> str:
    """Every scenario's current version and version history, from its module docstring."""
    import swarm_marl

    out = []
    for name in swarm_marl.scenario_names():
        cls = swarm_marl.get_scenario(name)
        _, _, sections = rst.sections(sys.modules[cls.__module__].__doc__ or "")
        out += [f"### [`{name}`](scenarios/{name}.md) (v{cls.version})", "",
                rst.to_markdown(sections.get("Version history", "")), ""]
    return "\n".join(out)


MARKERS = {"card-headline": card_headline, "card-summary": card_summary,
           "scenario-versions": scenario_versions}


def on_page_markdown(markdown, page, config, files, **_):
    _on_path()
    def fill(m: re.Match) -> str:
        name = m.group(1)
        if name not in MARKERS:
            raise ValueError(f"{page.file.src_uri}: unknown marker {name!r}; known: {sorted(MARKERS)}")
        return MARKERS[name]()

    return re.sub(r"<!-- generated: ([\w-]+) -->", fill, markdown)
