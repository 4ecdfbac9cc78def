"""A scenario's page of the site, written from the code at build time.

Everything on the page is read from the scenario itself, so a new field, reward term,
parameter or version appears without anyone editing the docs:

* the info table and the action space from an env built with the defaults;
* the observation layout from ``env.observation_layout`` (field, shape, bounds, meaning), with
  the symbolic shapes and bounds of the docstring's table beside the values at the defaults,
  and the fields that ``dynamics="unicycle"`` adds;
* every reward term from ``Params.DEFAULT_REWARD_WEIGHTS`` with its description from the
  docstring's Rewards section;
* cost components and the success criterion from ``Scenario.COST_COMPONENTS`` and
  ``Scenario.SUCCESS_DOC`` when the scenario declares them;
* every parameter with its default, checked range and meaning (:mod:`tools.docs_site.params`);
* the analytic baselines that run on it (each tried on the env, with what it warns);
* the prose sections and the version history from the module docstring.
"""

from __future__ import annotations

import importlib
import re
import sys
import warnings

import numpy as np

from tools.docs_site import rst
from tools.docs_site.media import EPISODE, best_law
from tools.docs_site.params import ParamRow, _num, param_rows

__all__ = ["MEDIA_DIR", "ScenarioDoc", "index_markdown", "scenario_markdown"]

#: where the pictures of the scenario pages live, relative to the ``scenarios/`` pages
MEDIA_DIR = "media"

# sections of the module docstring that the generated tables replace or that go elsewhere
_PROSE = ("Description", "Action space", "Observation space", "Rewards", "Starting state",
          "Episode end", "Arguments", "Version history")


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(rst.cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def doc_links(text: str, depth: str = "../") -> str:
    """A ``docs/<page>.md`` that a docstring mentions becomes a link to that page of the site."""
    from pathlib import Path

    docs = Path(__file__).resolve().parents[2] / "docs"

    def link(m: re.Match) -> str:
        page = m.group(1)
        return f"[docs/{page}]({depth}{page})" if (docs / page).is_file() else m.group(0)

    return re.sub(r"(?<![`/\w\[])docs/([\w/-]+\.md)", link, text)



def _bounds(low: float, high: float) -> str:
    return f"[{_num(float(low))}, {_num(float(high))}]"


def _box(space) -> str:
    """A Box as ``(shape,) float32`` plus its bounds, runs of equal bounds merged."""
    low, high = np.ravel(space.low), np.ravel(space.high)
    runs, start = [], 0
    for k in range(1, len(low) + 1):
        if k == len(low) or low[k] != low[start] or high[k] != high[start]:
            runs.append((start, k, low[start], high[start]))
            start = k
    shape = f"`Box{tuple(space.shape)}`, {space.dtype}"
    if len(runs) == 1:
        return f"{shape}, every entry in {_bounds(runs[0][2], runs[0][3])}"
    return shape + ": " + "; ".join(f"[{a}:{b}] in {_bounds(lo, hi)}" for a, b, lo, hi in runs)


class ScenarioDoc:
    """Everything a scenario page shows, read from the registered scenario ``name``."""

    def __init__(self, name: str) -> None:
        import swarm_marl

        self.name = name
        self.cls = swarm_marl.get_scenario(name)
        self.module = sys.modules[self.cls.__module__]
        self.title, self.preamble, self.sections = rst.sections(self.module.__doc__ or "")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.env = swarm_marl.parallel_env(name)
        self.agent = self.env.possible_agents[0]
        self.layout = self.env.observation_layout
        self.params = self.env.scenario.params

    # -- pieces ---------------------------------------------------------------------------
    def symbolic_fields(self) -> dict[str, tuple[str, str]]:
        """``{field: (shape, bounds)}`` as the docstring's observation table writes them."""
        out = {}
        for block in rst.paragraphs(self.sections.get("Observation space", "")):
            if not any(rst._TABLE_BORDER.match(line) for line in block.splitlines()):
                continue
            for line in rst._table(block).splitlines()[2:]:
                cells = [c.strip() for c in line.strip("|").split(" | ")]
                m = re.match(r"^`(\w+)`$", cells[0])
                if m and len(cells) >= 3:
                    out.setdefault(m.group(1), (cells[1], cells[2]))
        return out

    def observation_table(self) -> str:
        sym = self.symbolic_fields()
        rows = []
        for f in self.layout.fields:
            sl = self.layout.slices[f.name]
            shape, bounds = sym.get(f.name, ("", ""))
            rows.append([f"`{f.name}`", shape or str(tuple(f.shape)), bounds or "",
                         f"{tuple(f.shape)} in {_bounds(f.low, f.high)}, [{sl.start}:{sl.stop}]",
                         rst.inline(f.doc)])
        return _table(["field", "shape", "bounds", "at the defaults: shape, bounds, slice", "meaning"],
                      rows)

    def unicycle_fields(self) -> list[str]:
        """Fields that ``dynamics="unicycle"`` adds to the default layout (none in 3-D)."""
        import swarm_marl

        if self.params.dim != 2:
            return []
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                env = swarm_marl.parallel_env(self.name, dynamics="unicycle")
        except ValueError:
            return []
        have = {f.name for f in self.layout.fields}
        return [f"`{f.name}` {tuple(f.shape)} in {_bounds(f.low, f.high)}: {rst.inline(f.doc)}"
                for f in env.observation_layout.fields if f.name not in have]

    def reward_descriptions(self, seen: tuple[str, ...] = ()) -> dict[str, tuple[str, str]]:
        """``{term: (weight in the docstring, description)}`` from the Rewards section; "as in
        ``other``" is resolved to the other scenario's description."""
        import swarm_marl

        out: dict[str, tuple[str, str]] = {}
        for block in rst.paragraphs(self.sections.get("Rewards", "")):
            for item in rst.bullets(block) if re.match(r"^\s*[*-] ", block) else []:
                m = re.match(r"^((?:``\w+`` \[[^\]]*\](?:, )?)+)(.*?):\s+(.*)$", item)
                if not m:
                    continue
                qualifier, text = m.group(2).strip(" ,"), m.group(3)
                for term, weight in re.findall(r"``(\w+)`` \[([^\]]*)\]", m.group(1)):
                    desc = text
                    other = re.match(r"^as in ``(\w+)``", text)
                    if (other and other.group(1) in swarm_marl.scenario_names()
                            and other.group(1) not in seen + (self.name,)):
                        desc = (ScenarioDoc(other.group(1)).reward_descriptions(seen + (self.name,))
                                .get(term, ("", text))[1])
                    if qualifier:
                        desc = f"{qualifier}: {desc}"
                    out[term] = (weight, desc)
        return out

    def reward_table(self) -> str:
        described = self.reward_descriptions()
        rows = []
        for term, weight in self.cls.Params.DEFAULT_REWARD_WEIGHTS.items():
            rows.append([f"`{term}`", f"{weight:g}", rst.inline(described.get(term, ("", ""))[1])])
        return _table(["term", "default weight", "value per robot (before the weight)"], rows)

    def baselines(self) -> list[tuple[str, list[str]]]:
        """``[(law, [warnings])]`` for every analytic baseline that runs on the default env."""
        import baselines

        out = []
        for law in baselines.names():
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    baselines.make(law, self.env)
                except Exception:  # noqa: BLE001 - the law does not apply to this scenario
                    continue
            out.append((law, [str(w.message) for w in caught]))
        return out

    def param_tables(self) -> tuple[list[ParamRow], list[ParamRow]]:
        """(this scenario's own parameters, the common ones), each in declaration order."""
        from swarm_marl.scenarios.base import ScenarioParams

        common = {f for f in ScenarioParams.__dataclass_fields__}
        rows = param_rows(self.cls.Params)
        return [r for r in rows if r.name not in common], [r for r in rows if r.name in common]

    def prose(self, section: str, skip_tables: bool = False) -> str:
        text = self.sections.get(section, "")
        if skip_tables:  # the generated table replaces the docstring's, and its lead-in
            blocks = rst.paragraphs(text)
            table = [any(rst._TABLE_BORDER.match(x) for x in b.splitlines()) for b in blocks]
            text = "\n\n".join(b for k, b in enumerate(blocks) if not table[k] and not (
                k + 1 < len(blocks) and table[k + 1] and b.rstrip().endswith(":")))
        return doc_links(rst.to_markdown(text))


def _param_table(rows: list[ParamRow]) -> str:
    return _table(["parameter", "default", "checked range (at the defaults)", "meaning"],
                  [[f"`{r.name}`", r.default, r.valid, r.meaning] for r in rows])


def scenario_markdown(name: str) -> str:
    """The Markdown of the page of scenario ``name``."""
    import swarm_marl
    from swarm_marl.envs.registration import gym_id, pettingzoo_id

    doc = ScenarioDoc(name)
    cls, env, p = doc.cls, doc.env, doc.params
    law = best_law(name, env)
    space = env.observation_space(doc.agent)
    weights = ", ".join(f"{t} {w:g}" for t, w in cls.Params.DEFAULT_REWARD_WEIGHTS.items())
    laws = doc.baselines()
    versioned = f"swarm_marl.envs.{name}_v{cls.version}"
    has_versioned = importlib.util.find_spec(versioned) is not None
    out = [f"# {name}", "", f"*{doc_links(rst.inline(doc.title))}*", ""]
    caption_law = f"the `{law}` law" if law else "no analytic law"
    if law:
        steps = EPISODE.get(name, (200, 10))[0]
        out += [_table([f"{caption_law} (seed {0}, {steps} steps)",
                        f"`random` from the same start, after {steps} steps"],
                       [[f"![{name} under {law}]({MEDIA_DIR}/{name}.gif)",
                         f"![{name} under random]({MEDIA_DIR}/{name}_random.png)"]]), ""]
    info = [
        ["Import", f"`swarm_marl.parallel_env(\"{name}\")`"
         + (f", `from swarm_marl.envs import {name}_v{cls.version}`" if has_versioned else "")],
        ["Registry ids", f"PettingZoo `{pettingzoo_id(name)}`, Gymnasium `{gym_id(name)}` "
         "(the centralized view)"],
        ["Version", f"v{cls.version}"],
        ["Agents", f"{p.n_agents} by default (`n_agents`), named `{doc.agent}`, ..."],
        ["Action space", _box(env.action_space(doc.agent))],
        ["Observation space", f"`Box{tuple(space.shape)}`, {space.dtype}, "
         f"{len(doc.layout.fields)} named fields (below)"],
        ["Reward terms (default weights)", weights],
        ["Analytic baselines", ", ".join(f"`{b}`" for b, _ in laws) or "none"],
    ]
    out += [_table(["at a glance", ""], info), ""]
    intro = [doc.preamble] if doc.preamble.strip() else []
    out += ["## Description", "", doc_links(rst.to_markdown("\n\n".join(
        intro + [doc.sections.get("Description", "")]))), ""]

    out += ["## Action space", "", f"At the defaults: {_box(env.action_space(doc.agent))}.", "",
            doc.prose("Action space"), ""]

    out += ["## Observation space", "",
            "The flat observation of each robot, in order (`env.observation_layout.slices[field]` "
            "gives each slice; `obs_mode=\"dict\"` gives the fields by name). The shapes and "
            "bounds are the docstring's symbols; the values at the defaults are read from the "
            f"env (n = {p.n_agents}, d = {p.dim}, K = {p.max_neighbors}).", "",
            doc.observation_table(), ""]
    added = doc.unicycle_fields()
    if added:
        out += ["With `dynamics=\"unicycle\"` the layout gains, right after `velocity`:", ""]
        out += [f"* {line}" for line in added] + [""]
    out += [doc.prose("Observation space", skip_tables=True), ""]

    out += ["## Rewards", "", "Each robot's reward is `Σ_term reward_weights[term] · term`; "
            "`env.reward_terms` holds each term's value per robot before the weight.", "",
            doc.reward_table(), ""]
    rest = [b for b in rst.paragraphs(doc.sections.get("Rewards", ""))
            if not re.match(r"^\s*[*-] ", b) and not b.startswith("Per robot")]
    if rest:
        out += [doc_links(rst.to_markdown("\n\n".join(rest))), ""]

    costs = getattr(cls, "COST_COMPONENTS", None)
    success = getattr(cls, "SUCCESS_DOC", None)
    if costs or success:
        out += ["## Cost and success", ""]
        if costs:
            out += ["Cost components (signed as costs: lower is better):", "",
                    _table(["component", "meaning"],
                           [[f"`{k}`", rst.inline(v)] for k, v in costs.items()]), ""]
        if success:
            out += ["**Success:** " + doc_links(rst.inline(success)), ""]

    for section in ("Starting state", "Episode end"):
        if section in doc.sections:
            out += [f"## {section}", "", doc.prose(section), ""]
    for section, body in doc.sections.items():
        if section not in _PROSE:
            out += [f"## {section}", "", doc_links(rst.to_markdown(body)), ""]

    out += ["## Analytic baselines", "",
            "The laws of `baselines` that run on this scenario's observations (each built on the "
            "default env; what a law can only approximate here, it says):", ""]
    for b, said in laws:
        out.append(f"* `{b}`" + (": " + " ".join(rst.inline(s) for s in said) if said else ""))
    out += ["", "```python", "import swarm_marl, baselines", "",
            f"env = swarm_marl.parallel_env(\"{name}\")",
            f"policy = baselines.make(\"{law or (laws[0][0] if laws else 'local_aggregation')}\", env)",
            "obs, infos = env.reset(seed=0)",
            "while env.agents:",
            "    obs, rewards, terminations, truncations, infos = env.step(policy.act(obs))",
            "```", ""]

    own, common = doc.param_tables()
    out += ["## Parameters", "",
            "Keywords of `parallel_env` / `env` (and of the other routes), validated at construction: "
            "an unknown or out-of-range value fails with an error naming it. The checked range is "
            "the one the validation enforces, read from it with the other parameters at their "
            "defaults (a bound that depends on them follows them; the meaning gives the rule).", ""]
    if own:
        out += [f"Parameters of `{name}`:", "", _param_table(own), ""]
    out += ["Parameters every scenario accepts (defaults of this scenario):", "",
            _param_table(common), ""]
    extra = [b for b in rst.paragraphs(doc.sections.get("Arguments", ""))[1:]
             if not re.match(r"^\s*[*-] ", b)]
    if extra:
        out += [doc_links(rst.to_markdown("\n\n".join(extra))), ""]
    learner = dict(getattr(cls, "LEARNER_PARAMS", {}) or {})
    if learner:
        out += ["Parameters set on top of the defaults for learners whose policies squash their "
                "actions into the bounds (BenchMARL's tasks and the benchmark card; a user's own "
                "value wins): " + ", ".join(f"`{k}={v!r}`" for k, v in learner.items()) + ".", ""]

    out += ["## Version history", "", f"Current version: **v{cls.version}**.", "",
            doc.prose("Version history"), ""]
    del swarm_marl
    return "\n".join(out)


def index_markdown(names: list[str]) -> str:
    """The overview page of every scenario, one row each."""
    rows = []
    for name in names:
        doc = ScenarioDoc(name)
        thesis = re.search(r"\(thesis ([^;)]*)", doc.title)
        weights = ", ".join(f"{t} {w:g}" for t, w in doc.cls.Params.DEFAULT_REWARD_WEIGHTS.items())
        own = [f.name for f in doc.layout.fields if f.name not in
               ("velocity", "neighbor_count", "neighbor_rel_pos", "neighbor_rel_vel", "neighbor_mask")]
        rows.append([f"[`{name}`]({name}.md)", thesis.group(1) if thesis else "",
                     str(doc.params.n_agents), ", ".join(f"`{f}`" for f in own) or "—",
                     _box(doc.env.action_space(doc.agent)).split(",")[0], weights,
                     ", ".join(f"`{b}`" for b, _ in doc.baselines())])
    table = _table(["scenario", "thesis", "agents", "observation beyond own velocity and the K "
                    "nearest neighbours", "action", "reward terms (default weights)",
                    "analytic baselines"], rows)
    return "\n".join([
        "# Scenarios", "",
        "Every scenario is a PettingZoo `ParallelEnv` (and AEC env) of kinematic robots that see "
        "only the neighbours inside a visibility radius. Each page below is written from the "
        "scenario's code when the site is built: its observation layout, action space, reward "
        "terms, parameters with their defaults and checked ranges, and version history, with "
        "a GIF of its best analytic law and a still of `random`.", "",
        table, "",
        "The mathematics behind each task (models, equations and theorems numbered as in the "
        "thesis) is in the [theory](../theory.md); the generic options every scenario shares "
        "are under [Using the environments](../usage.md), [faults and noise](../faults.md) and "
        "[unicycle dynamics](../unicycle.md).", ""])
