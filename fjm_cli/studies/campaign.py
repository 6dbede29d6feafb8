"""Paired Monte Carlo campaigns: the same random draws of the uncertainty for every controller
(common random numbers), each controller's draws run as a resumable sweep of given points.

A space file declares the distributions, by the paths of ``--set``::

    name: uncertain
    description: what is drawn
    overlay:            # merged into every experiment first, like --overlay
      uncertainty: {parameters: {mass: {steps: [{time: 10.0, change: 0.0}]}}}
    distributions:
      uncertainty.parameters.mass.steps.0.change: uniform(0.0, 0.5)
      reference.amplitude: normal(0.2, 0.05, low=0.1, high=0.3)

Draw i comes from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))`` (the i-th
child of ``SeedSequence(seed).spawn``): one uniform u_j per distribution, in file order, and
each value is its distribution's inverse CDF at u_j. So draw i is the same for every
controller, on any machine and with any number of workers, and does not depend on --draws.
"""

from __future__ import annotations

import ast
import csv
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fjm_cli.io.atomic import json_safe, write_text
from fjm_cli.io.config import ExperimentError, dump_yaml, is_int_field, set_path, validate
from fjm_cli.studies.sweep import (
    STATUS_COLUMNS,
    Param,
    Progress,
    Spec,
    SweepError,
    point_experiment,
    read_results,
    run_sweep,
)

METRICS = ("max_ss_error", "itae", "tau_variation")  # the campaign's summary metrics
MAX_DRAWS = 100_000
DIST_ARGS = {"uniform": 2, "normal": 2, "lognormal": 2, "choice": 1}


class CampaignError(ValueError):
    """A bad space file or campaign folder; the message names the file and the field."""


# ---------------------------------------------------------------------------- distributions
@dataclass(frozen=True)
class Dist:
    """One distribution of a space file; ``value(u)`` is its inverse CDF at u in [0, 1)."""

    path: str
    kind: str
    args: tuple[Any, ...]
    low: float = -math.inf  # truncation of normal and lognormal
    high: float = math.inf

    def value(self, u: float) -> Any:
        from scipy.special import ndtr, ndtri

        if self.kind == "uniform":
            lo, hi = self.args
            return float(lo + (hi - lo) * u)
        if self.kind == "choice":
            (values,) = self.args
            return values[min(int(u * len(values)), len(values) - 1)]
        mu, sd = self.args
        lo, hi = self.low, self.high
        if self.kind == "lognormal":
            lo = math.log(lo) if lo > 0 else -math.inf
            hi = math.log(hi) if hi < math.inf else math.inf
        a, b = float(ndtr((lo - mu) / sd)), float(ndtr((hi - mu) / sd))
        x = mu + sd * float(ndtri(a + (b - a) * u))
        x = min(max(x, lo), hi)  # the last ulp of the inverse CDF stays inside the window
        return float(math.exp(x)) if self.kind == "lognormal" else float(x)


def parse_dist(path: str, text: Any, where: str) -> Dist:
    """``uniform(lo, hi)``, ``normal(mu, sd[, low=, high=])``, ``lognormal(mu, sigma[, low=,
    high=])`` (mu, sigma of the logarithm; low, high of the value) or ``choice([a, b, ...])``."""
    if not isinstance(text, str):
        raise CampaignError(f"{where}: expected a distribution such as 'uniform(0.0, 1.0)'")
    try:
        call = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        call = None
    if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name):
        raise CampaignError(f"{where}: {text!r} is not a distribution such as 'uniform(0, 1)'")
    kind = call.func.id
    if kind not in DIST_ARGS:
        raise CampaignError(
            f"{where}: unknown distribution {kind!r}; choose from {', '.join(DIST_ARGS)}"
        )
    try:
        args = tuple(ast.literal_eval(a) for a in call.args)
        kw = {k.arg: ast.literal_eval(k.value) for k in call.keywords}
    except (ValueError, TypeError, SyntaxError):
        raise CampaignError(f"{where}: {text!r}: the arguments must be numbers") from None
    if len(args) != DIST_ARGS[kind]:
        raise CampaignError(f"{where}: {kind} takes {DIST_ARGS[kind]} arguments, got {len(args)}")
    allowed = {"low", "high"} if kind in ("normal", "lognormal") else set()
    if set(kw) - allowed:
        bad = sorted(set(kw) - allowed)[0]
        raise CampaignError(f"{where}: {kind} takes no argument {bad!r}")
    if kind == "choice":
        values = args[0]
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{where}: choice takes a non-empty list, e.g. choice([1, 2])")
        if not all(_is_number(v) for v in values):
            raise CampaignError(f"{where}: choice: every value must be a finite number")
        return Dist(path, kind, (tuple(values),))
    if not all(_is_number(v) for v in (*args, *kw.values())):
        raise CampaignError(f"{where}: {text!r}: every argument must be a finite number")
    low, high = float(kw.get("low", -math.inf)), float(kw.get("high", math.inf))
    if kind == "uniform" and not args[0] < args[1]:
        raise CampaignError(f"{where}: uniform(lo, hi) needs lo < hi")
    if kind != "uniform":
        if not args[1] > 0:
            raise CampaignError(f"{where}: {kind}: the standard deviation must be > 0")
        if not low < high:
            raise CampaignError(f"{where}: {kind}: needs low < high")
        if kind == "lognormal" and high <= 0:
            raise CampaignError(f"{where}: lognormal: high must be > 0")
    return Dist(path, kind, tuple(float(a) for a in args), low, high)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


# ----------------------------------------------------------------------------------- space
@dataclass(frozen=True)
class Space:
    name: str
    description: str
    overlay: dict[str, Any]
    dists: tuple[Dist, ...]
    source: str

    def draw(self, seed: int, i: int) -> tuple[Any, ...]:
        """The values of draw ``i`` (see the module's docstring)."""
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,)))
        u = rng.random(len(self.dists))
        return tuple(d.value(float(x)) for d, x in zip(self.dists, u, strict=True))

    def draw_overlay(self, values: tuple[Any, ...]) -> dict[str, Any]:
        """The overlay of one draw: the space's overlay with the drawn values set, which
        ``fjm run EXPERIMENT --overlay draws/NNNN.yaml`` takes."""
        data = json.loads(json.dumps(self.overlay))
        for d, v in zip(self.dists, values, strict=True):
            node: Any = data
            keys = d.path.split(".")
            for k in keys[:-1]:
                node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
            if isinstance(node, list):
                node[int(keys[-1])] = v
            else:
                node[keys[-1]] = v
        return data


def load_space(path: str | Path) -> Space:
    """Read and check a space file (one line naming the file and field on any problem)."""
    from fjm_cli.io.config import parse_yaml_file, resolve_input

    p = resolve_input(path)
    try:
        data = parse_yaml_file(p, "space")
    except ExperimentError as err:
        raise CampaignError(str(err)) from None
    if not isinstance(data, dict):
        raise CampaignError(f"{p}: a space file is a mapping with 'distributions'")
    unknown = sorted(set(data) - {"name", "description", "overlay", "distributions"})
    if unknown:
        raise CampaignError(
            f"{p}: {unknown[0]}: unknown field (a space has name, description, overlay and "
            "distributions)"
        )
    overlay = data.get("overlay") or {}
    if not isinstance(overlay, dict):
        raise CampaignError(f"{p}: overlay: expected a mapping (an overlay of the experiments)")
    dists = data.get("distributions")
    if not isinstance(dists, dict) or not dists:
        raise CampaignError(f"{p}: distributions: expected a mapping of PATH: distribution")
    out = []
    for key, text in dists.items():
        where = f"{p}: distributions.{key}"
        if not isinstance(key, str) or not all(key.split(".")):
            raise CampaignError(f"{where}: not a field path such as plant.mass")
        out.append(parse_dist(key, text, where))
        node: Any = overlay  # a path into a list needs that list in the overlay
        for k in key.split(".")[:-1]:
            if isinstance(node, list):
                if not (k.isdigit() and int(k) < len(node)):
                    raise CampaignError(f"{where}: {k!r} is not an item of the overlay's list")
                node = node[int(k)]
            elif isinstance(node, dict):
                node = node.get(k, {})
        if isinstance(node, list) and not (
            key.split(".")[-1].isdigit() and int(key.split(".")[-1]) < len(node)
        ):
            raise CampaignError(f"{where}: not an item of the overlay's list")
    return Space(
        str(data.get("name") or p.stem), str(data.get("description") or ""), overlay,
        tuple(out), str(p),
    )  # fmt: skip


# -------------------------------------------------------------------------------- campaign
@dataclass
class Campaign:
    """What ``run_campaign`` returns: the folder, the controllers and their rows."""

    folder: Path
    names: list[str]
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    progress: Progress = field(default_factory=Progress)


def _experiments(
    paths: list[str | Path], space: Space, sets: list[str]
) -> list[tuple[str, dict[str, Any], str]]:
    """(name, resolved base with the space's overlay, source) per experiment file."""
    from fjm_cli.io.config import apply_overrides, deep_merge, read_raw

    out = []
    for path in paths:
        source = f"{path} + {space.source}"
        raw = deep_merge(read_raw(path), space.overlay)
        base = validate(apply_overrides(raw, sets, source), source).to_dict()
        out.append((str(base["name"]), base, source))
    names = [n for n, _, _ in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CampaignError(f"two experiments are both named {twice[0]!r}; rename one")
    return out


def _spec(space: Space, base: dict[str, Any], draws: list[tuple[Any, ...]]) -> Spec:
    params = []
    for d in space.dists:
        keys = tuple(d.path.split("."))
        try:
            set_path(json.loads(json.dumps(base)), list(keys), 0.0, space.source, d.path)
        except ExperimentError as err:
            msg = str(err).split(": ", 1)[-1].replace("--set ", "")
            raise CampaignError(f"{space.source}: distributions.{d.path}: {msg}") from None
        if is_int_field(keys, base) and not (
            d.kind == "choice" and all(isinstance(v, int) for v in d.args[0])
        ):
            raise CampaignError(
                f"{space.source}: distributions.{d.path}: a whole-number field takes "
                "choice([...]) of whole numbers"
            )
        _list_in_overlay(space, base, keys)
        params.append(Param(d.path, (keys,)))
    return Spec(tuple(params), table=tuple(draws))


def _list_in_overlay(space: Space, base: dict[str, Any], keys: tuple[str, ...]) -> None:
    """A path through a list of the experiment needs that whole list in the space's overlay,
    so that a draw is also an overlay file (an overlay replaces a list, it does not merge)."""
    node_b: Any = base
    node_o: Any = space.overlay
    for n, k in enumerate(keys):
        if isinstance(node_b, list):
            if not isinstance(node_o, list) or not k.isdigit() or int(k) >= len(node_o):
                where = ".".join(keys[:n])
                raise CampaignError(
                    f"{space.source}: distributions.{'.'.join(keys)}: {where} is a list; put "
                    "the whole list in the space's overlay"
                )
            node_b, node_o = node_b[int(k)] if int(k) < len(node_b) else None, node_o[int(k)]
        else:
            node_b = node_b.get(k) if isinstance(node_b, dict) else None
            node_o = node_o.get(k) if isinstance(node_o, dict) else None


def check_draws(space: Space, exps, draws: list[tuple[Any, ...]]) -> list[Spec]:
    """Every draw of every experiment is valid before anything runs (one line otherwise)."""
    specs = []
    for _, base, source in exps:
        spec = _spec(space, base, draws)
        for i, values in enumerate(draws):
            try:
                point_experiment(base, spec, values, source)
            except ExperimentError as err:
                raise CampaignError(
                    f"{space.source}: draw {i} is not a valid experiment: {err}; narrow or "
                    "truncate the distribution"
                ) from None
        specs.append(spec)
    return specs


def draw_name(i: int) -> str:
    return f"{i:04d}.yaml"


def run_campaign(
    experiments: list[str | Path],
    space_path: str | Path,
    draws: int,
    seed: int,
    out: Path,
    sets: list[str] | None = None,
    jobs: int | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    tolerance: float = 0.01,
    on_progress: Callable[[int, int], None] | None = None,
) -> Campaign:
    """Run (or continue) a campaign into ``out``: per experiment a sweep of the draws under
    ``out/runs/NAME``; then ``results.csv``, ``campaign.json`` and ``campaign.md``."""
    from fjm_cli.io.atomic import MANIFEST, check_target, clean_start, write_manifest

    if not 1 <= draws <= MAX_DRAWS:
        raise CampaignError(f"--draws {draws}: needs 1..{MAX_DRAWS}")
    if not tolerance > 0:
        raise CampaignError(f"--tolerance {tolerance}: must be > 0 rad")
    space = load_space(space_path)
    exps = _experiments(experiments, space, sets or [])
    values = [space.draw(seed, i) for i in range(draws)]
    specs = check_draws(space, exps, values)
    check_target(out)
    manifest = {
        "space": space.source, "seed": seed, "draws": draws,
        "experiments": {n: b for n, b, _ in exps},
    }  # fmt: skip
    mfile = out / "campaign.yaml"
    if mfile.is_file():
        from fjm_cli.io.config import parse_yaml_file

        old = parse_yaml_file(mfile, "campaign manifest") or {}
        for key in ("seed", "draws", "experiments"):
            same = json.dumps(old.get(key), sort_keys=True) == json.dumps(
                manifest[key], sort_keys=True
            )
            if not same:
                raise CampaignError(
                    f"{out}: holds a campaign with other {key}; choose another --out"
                )
    else:
        clean_start(out, (MANIFEST, mfile.name))  # of a campaign killed while it made it
        if out.exists() and any(f.name != MANIFEST for f in out.iterdir()):
            raise CampaignError(f"{out}: not empty and not a campaign folder; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, "campaign")
    write_text(mfile, dump_yaml(manifest))
    overlay_file = out / "overlay.yaml"
    write_text(overlay_file, dump_yaml(space.overlay))
    (out / "draws").mkdir(exist_ok=True)
    for i, v in enumerate(values):
        f = out / "draws" / draw_name(i)
        if not f.is_file():
            write_text(f, dump_yaml(space.draw_overlay(v)))
    total, base_done = draws * len(exps), 0
    prog = Progress(total=total)
    for (name, _base, _), spec, path in zip(exps, specs, experiments, strict=True):

        def show(p: Progress, offset: int = base_done) -> None:
            if on_progress:
                on_progress(offset + p.done, total)

        _, p = run_sweep(
            path, [], out / "runs" / name, sets, jobs, executor=executor,
            scheduler=scheduler, on_progress=show, overlays=[overlay_file], spec=spec,
        )  # fmt: skip
        base_done += draws
        prog.skipped += p.skipped
        prog.diverged += p.diverged
        prog.errors += p.errors
    prog.done = total
    names = [n for n, _, _ in exps]
    rows = collect_rows(out, names)
    write_rows(out / "results.csv", rows, [d.path for d in space.dists])
    summary = summarize(rows, names, draws, tolerance)
    summary.update(space=space.name, description=space.description, seed=seed)
    write_text(out / "campaign.json", json.dumps(json_safe(summary)[0], indent=1) + "\n")
    write_text(out / "campaign.md", markdown(summary))
    return Campaign(out, names, rows, summary, prog)


def collect_rows(out: Path, names: list[str]) -> list[dict[str, Any]]:
    rows = []
    for name in names:
        _, found = read_results(out / "runs" / name)
        for r in found:
            rows.append({"controller": name, "draw": int(r.pop("point")), **r})
    return rows


def write_rows(path: Path, rows: list[dict[str, Any]], paths: list[str]) -> None:
    """One row per (controller, draw), the sweep's columns after those two."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["controller", "draw", *paths, *STATUS_COLUMNS])
    for r in rows:
        w.writerow([r[c] if r.get(c) is not None else "" for c in ["controller", "draw", *paths,
                    *STATUS_COLUMNS]])  # fmt: skip
    write_text(path, buf.getvalue())


# ---------------------------------------------------------------------------- statistics
def metric_array(rows: list[dict[str, Any]], metric: str) -> np.ndarray:
    """A metric by draw; a failure (not ok, or a metric that is not finite) is +inf."""
    out = np.full(len(rows), np.inf)
    for k, r in enumerate(rows):
        v = r.get(metric)
        if r.get("status") == "ok" and isinstance(v, float) and math.isfinite(v):
            out[k] = v
    return out


def summarize(
    rows: list[dict[str, Any]], names: list[str], draws: int, tolerance: float
) -> dict[str, Any]:
    from fjm_cli.studies.stats import holm, paired, quantile_ci, wilson

    by: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for r in rows:
        by[r["controller"]].append(r)
    per: dict[str, Any] = {}
    arrays: dict[str, dict[str, np.ndarray]] = {}
    for n in names:
        rs = sorted(by[n], key=lambda r: r["draw"])
        errors = sum(r["status"] == "error" for r in rs)
        rs = [r for r in rs if r["status"] != "error"]
        arrays[n] = {m: metric_array(rs, m) for m in METRICS}
        arrays[n]["draw"] = np.array([r["draw"] for r in rs])
        ok = int(np.sum(arrays[n]["max_ss_error"] <= tolerance))
        lo, hi = wilson(ok, len(rs))
        entry: dict[str, Any] = {
            "draws": len(rs), "errors": errors,
            "diverged": sum(r["status"] == "diverged" for r in rs),
            "success": ok, "success_rate": ok / len(rs) if rs else None,
            "success_ci": [lo, hi],
        }  # fmt: skip
        for m in METRICS:
            x = arrays[n][m]
            med = quantile_ci(x, 0.5) if x.size else (math.nan,) * 3
            p90 = quantile_ci(x, 0.9) if x.size else (math.nan,) * 3
            entry[m] = {
                "median": med[0], "median_ci": [med[1], med[2]],
                "p90": p90[0], "p90_ci": [p90[1], p90[2]],
                "worst": float(x.max()) if x.size else math.nan,
            }  # fmt: skip
        per[n] = entry
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            common = np.intersect1d(arrays[a]["draw"], arrays[b]["draw"])
            ia = np.searchsorted(arrays[a]["draw"], common)
            ib = np.searchsorted(arrays[b]["draw"], common)
            pair: dict[str, Any] = {"a": a, "b": b}
            for m in METRICS:
                pair[m] = paired(arrays[a][m][ia], arrays[b][m][ib])
            pairs.append(pair)
    for m in METRICS:
        for pair, adj in zip(pairs, holm([p[m]["p"] for p in pairs]), strict=True):
            pair[m]["p_holm"] = adj
    return {"draws": draws, "tolerance": tolerance, "controllers": per, "pairs": pairs}


def _g(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return "failed" if math.isinf(v) else f"{v:.3g}"


def markdown(s: dict[str, Any]) -> str:
    """campaign.md: rates and quantiles per controller, then the pairs."""
    from fjm_cli.core.metric_names import METRIC_UNITS

    lines = [
        f"# Campaign {s.get('space', '')}: {s['draws']} paired draws, seed {s.get('seed', 0)}",
        "",
        s.get("description", ""),
        "",
        f"Success: bounded and max_ss_error <= {s['tolerance']:g} rad, with a Wilson 95 % "
        "interval. Quantiles over every draw, a failure counting as worse than any value "
        '("failed"), with percentile-bootstrap 95 % intervals.',
        "",
        "| controller | success | 95 % interval | diverged | errors |",
        "|---|---|---|---|---|",
    ]
    for n, e in s["controllers"].items():
        lo, hi = e["success_ci"]
        rate = "-" if e["success_rate"] is None else f"{100 * e['success_rate']:.1f} %"
        lines.append(
            f"| {n} | {e['success']}/{e['draws']} ({rate}) | {100 * lo:.1f}-{100 * hi:.1f} % | "
            f"{e['diverged']} | {e['errors']} |"
        )
    for m in METRICS:
        unit = METRIC_UNITS.get(m, "")
        lines += ["", f"## {m} [{unit}]", "", "| controller | median [95 % CI] | p90 [95 % CI] | "
                  "worst |", "|---|---|---|---|"]  # fmt: skip
        for n, e in s["controllers"].items():
            q = e[m]
            lines.append(
                f"| {n} | {_g(q['median'])} [{_g(q['median_ci'][0])}, {_g(q['median_ci'][1])}] "
                f"| {_g(q['p90'])} [{_g(q['p90_ci'][0])}, {_g(q['p90_ci'][1])}] | "
                f"{_g(q['worst'])} |"
            )
    lines += [
        "",
        "## Pairs",
        "",
        "A's win rate: the share of draws where A's metric is lower (ties half). p: two-sided "
        "Wilcoxon signed-rank test of the paired differences, Holm-corrected over the pairs.",
        "",
        "| A | B | max_ss_error: A wins | p (Holm) | itae: A wins | p (Holm) |",
        "|---|---|---|---|---|---|",
    ]
    for p in s["pairs"]:
        a, b = p["max_ss_error"], p["itae"]
        lines.append(
            f"| {p['a']} | {p['b']} | {100 * a['win_rate']:.1f} % | {a['p_holm']:.2g} | "
            f"{100 * b['win_rate']:.1f} % | {b['p_holm']:.2g} |"
        )
    return "\n".join(lines) + "\n"


def only(
    experiments: list[str | Path], space_path: str | Path, seed: int, index: int,
    sets: list[str] | None = None,
) -> tuple[tuple[Any, ...], dict[str, Any], list[tuple[str, dict[str, Any]]]]:  # fmt: skip
    """Draw ``index`` alone: its values, its overlay and each experiment's metrics."""
    from fjm_cli.sim.simulation import simulate

    if index < 0:
        raise CampaignError(f"--only {index}: a draw index is >= 0")
    space = load_space(space_path)
    exps = _experiments(experiments, space, sets or [])
    values = space.draw(seed, index)
    results = []
    for (name, base, source), spec in zip(exps, check_draws(space, exps, [values]), strict=True):
        exp = point_experiment(base, spec, values, source)
        results.append((name, simulate(exp, record=False).metrics))
    return values, space.draw_overlay(values), results


__all__ = ["CampaignError", "SweepError", "load_space", "only", "run_campaign"]
