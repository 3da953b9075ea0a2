"""The report's tables of cell scores (SPEC 7; docs/scores.md): what the paper's metric cannot
tell apart. The zero-shot and the adapted greedy values scored between a random walk (0) and the
oracle (1), as IQM with a stratified bootstrap interval, mean and optimality gap
(``score_table``); the probability of improvement and paired verdicts between methods
(``improvement_table``); today's peers (``peers_section``); the utility losses against the exact
coverage set (``utility_table``); selection against execution (``selection_table``); all of them
with their notes (``quality_tables``).

Input everywhere: ``runs``, a dict ``{(env, method, condition): result}`` of ``jobs`` results,
and ``summaries``, ``score_summaries(runs)``.
"""

from __future__ import annotations

import numpy as np

from immorl_jax import methods
from immorl_jax.experiments import claims
from immorl_jax.experiments import compare as compare_mod
from immorl_jax.experiments.config import CONDITIONS
from immorl_jax.report.tables import ALPHA, envs_of, fmt, label, method_order, oracle_label


def fmt_score(x: float | None) -> str:
    """A score, an aggregate of scores or a probability: two decimals (the margin is 0.05)."""
    return "–" if x is None else f"{x:.2f}"


def _fmt_interval(estimate, low, high) -> str:
    return f"{fmt_score(estimate)} [{fmt_score(low)}, {fmt_score(high)}]"


def _mean_std(values) -> str:
    v = np.asarray(values, np.float64)
    return fmt(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else None)


def score_summaries(runs) -> dict[tuple[str, str], dict]:
    """``{(env, condition): compare.score_summary(...)}`` for every (env, condition) of ``runs``
    in which some result has cell scores (SPEC 7), in table order."""
    out = {}
    for env in envs_of(runs):
        for condition in CONDITIONS:
            rs = {m: runs[(e, m, c)] for e, m, c in runs if e == env and c == condition}
            rs = {m: rs[m] for m in method_order(rs)}
            if any(compare_mod.measure_values(r, k) is not None for r in rs.values() for k in compare_mod.MEASURES):
                out[(env, condition)] = compare_mod.score_summary(rs)
    return out


def _reference_rows(env: str, condition: str, rs: dict[str, dict], measure: str) -> list[str]:
    """The oracle's row (score 1) and the random policy's (score 0): their value sums."""
    vals = next((v for v in (compare_mod.measure_values(r, measure) for r in rs.values()) if v is not None), None)
    if vals is None:
        return []
    _, best, rand = vals
    return [f"| {env.upper()} | {condition} | {oracle_label(env)} | {_mean_std(best.sum(1))} | 1 | 1 | 0 | | | |",
            f"| {env.upper()} | {condition} | random walk | {_mean_std(rand.sum(1))} | 0 | 0 | 1 | | | |"]


def score_table(runs, summaries: dict[tuple[str, str], dict], measure: str) -> str:
    """Every env, condition and method for one of ``compare.MEASURES`` (SPEC 7): the sum of its
    values over the test preferences (mean ± std over runs), then over all (run, preference)
    cell scores the IQM with its stratified bootstrap 95 % interval, the mean, the optimality
    gap, how many cells lie below 0 and outside [-1.5, 1.5], and how many loop (every greedy
    rollout at the step cap: ``compare.looping_cells``; "–" where an env's returns cannot show
    it); the oracle's and the random
    walk's rows (scores 1 and 0; ``oracle_label``: "a bound" for SAR's). "–" where a result lacks
    the values."""
    head = (f"| env | condition | method | {compare_mod.MEASURE_LABELS[measure]} value, sum over the preferences "
            f"(mean ± std) | IQM [95 % CI] | mean | optimality gap | cells < 0 | cells outside ±{compare_mod.OUTSIDE:g} "
            "| looping cells |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for (env, condition), summ in summaries.items():
        rs = {m: runs[(env, m, condition)] for m in summ["cells"]}
        for m, r in rs.items():
            vals = compare_mod.measure_values(r, measure)
            agg = summ["aggregates"][m][measure]
            if vals is None or agg is None:
                lines.append(f"| {env.upper()} | {condition} | {label(m)} | – | – | – | – | – | – | – |")
                continue
            loops = compare_mod.looping_cells(r, measure)
            looping = "–" if loops is None else str(int(loops.sum()))
            lines.append(f"| {env.upper()} | {condition} | {label(m)} | {_mean_std(vals[0].sum(1))} | "
                         f"{_fmt_interval(agg['iqm'], *agg['iqm_ci'])} | {fmt_score(agg['mean'])} | "
                         f"{fmt_score(agg['optimality_gap'])} | {agg['below_zero']} of {agg['cells']} | {agg['outside']} "
                         f"| {looping} |")
        lines += _reference_rows(env, condition, rs, measure)
    return "\n".join(lines)


def _score_notes(summaries: dict[tuple[str, str], dict], measure: str) -> str:
    aggs = [a for s in summaries.values() for per in s["aggregates"].values() for a in [per[measure]] if a is not None]
    missing = any(per[measure] is None for s in summaries.values() for per in s["cells"].values())
    gaps = {}  # per env, the smallest oracle − random gap of any of its cells (both conditions)
    for (env, _), summ in summaries.items():
        if summ["min_gap"][measure] is not None:
            gaps[env] = min(gaps.get(env, np.inf), summ["min_gap"][measure])
    notes = []
    if gaps:
        degenerate = sum(a["degenerate"] for a in aggs)
        per_env = ", ".join(f"{env.upper()} {gap:.3g}" for env, gap in gaps.items())
        notes.append(f"Degenerate cells (oracle − random ≤ {compare_mod.DEGENERATE_GAP:g} of the preference's "
                     f"return range; left out and counted): {degenerate}. The smallest oracle − random gap of any cell, "
                     f"as a share of its preference's return range, per env: {per_env} (an env whose bounds are wide "
                     "has small shares without small gaps in reward).")
    if any(a["optimality_gap"] > 1 for a in aggs):
        notes.append("An optimality gap above 1 means the cells' mean (each counted at most 1) lies below the "
                     "random walk's 0: the method's greedy policies do worse than moving at random.")
    if missing:
        notes.append("– : the result holds no such values"
                     + (" (a results file written before the adapted greedy values were recorded)" if measure == "adapted" else "")
                     + ".")
    return " ".join(notes)


def trade_off_line(runs) -> str:
    """One sentence (SPEC 2): per env, how many of its stationary runs' layouts have a trade-off,
    an exact coverage set (``result["coverage_set"]``) of at least 2 points, and the sizes. Empty
    when no result records coverage sets."""
    parts = []
    for env in envs_of(runs):
        sets = next((r["coverage_set"] for (e, m, c), r in runs.items()
                     if e == env and c == "stationary" and r.get("coverage_set")), None)
        if sets is None:
            continue
        sizes = [len(s) for s in sets]
        counts = ", ".join(f"{k} points: {sizes.count(k)}" for k in sorted(set(sizes)))
        layout = next(r["config"].get("layout", "?") for (e, m, c), r in runs.items() if e == env)
        parts.append(f"{env.upper()} {sum(k >= 2 for k in sizes)} of {len(sizes)} ({layout} layouts; {counts})")
    if not parts:
        return ""
    return ("Layouts with a trade-off (an exact coverage set of at least 2 points, so no one policy is optimal "
            "at every preference; stationary runs): " + "; ".join(parts) + ". The non-stationary condition's "
            "moves are random, as the paper's, and not screened, so its layouts in force may lose the trade-off "
            "(docs/decisions.md counts them for the default runs).")


def _pair_label(pair: str) -> str:
    a, b = pair.split(" vs ")
    return f"{label(a)} vs {label(b)}"


def improvement_table(runs, summaries: dict[tuple[str, str], dict]) -> str:
    """Every pair of methods in every env and condition (SPEC 7): for each measure, P(X > Y)
    with its 95 % interval (``compare.improvement``, rliable's probability of improvement: a run
    of X against a run of Y at the same preference, over all pairs of runs) and the paired
    verdict on the per-run scores (X − Y, ``claims.compare_pair`` with ``claims.SCORE_MARGIN``)."""
    head = ["env", "condition", "X vs Y"]
    for k in compare_mod.MEASURES:
        head += [f"{compare_mod.MEASURE_LABELS[k]}: P(X > Y) [95 % CI]",
                 f"{compare_mod.MEASURE_LABELS[k]}: paired verdict (mean X − Y)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (env, condition), summ in summaries.items():
        per_run = {m: compare_mod.scores(runs[(env, m, condition)]) for m in summ["cells"]}
        for pair in summ["improvement"]:
            cells = _pair_cells(summ, per_run, pair)
            lines.append("| " + " | ".join([env.upper(), condition, _pair_label(pair)]
                                           + [c for k in compare_mod.MEASURES for c in cells[k]]) + " |")
    return "\n".join(lines)


def _pair_cells(summ: dict, per_run: dict, pair: str) -> dict[str, tuple[str, str]]:
    """``{measure: (P(X > Y) [95 % CI], paired verdict (mean X − Y))}`` of one "X vs Y" pair of
    an (env, condition)'s ``compare.score_summary``; ``per_run``: each method's
    ``compare.scores``."""
    a, b = pair.split(" vs ")
    out = {}
    for k, score in zip(compare_mod.MEASURES, compare_mod.SCORES):
        poi = summ["improvement"][pair][k]
        t = claims.compare_pair(per_run[a][score], per_run[b][score], claims.SCORE_MARGIN)
        out[k] = ("–" if poi is None else _fmt_interval(*poi),
                  "–" if t is None else f"{t['verdict']} ({t['mean_difference']:+.2f})")
    return out


def peers_section(runs, summaries: dict[tuple[str, str], dict]) -> tuple[str, str] | None:
    """``(title, markdown)``: today's tabular peers (role ``methods.PEER``: GPI-LS, MPMOQL-OLS)
    beside the paper's method, in every env and condition, on the zero-shot and the adapted
    cell scores (SPEC 7): each one's IQM with its 95 % interval, rliable's P(proposed > peer)
    and the paired verdict, as ``improvement_table`` computes them, and how many slots each run's
    set holds (``_slots_held``), with ``PEERS_NOTE``. None
    when the runs hold no peer or no proposed method. The peers are in no claim: their
    presence leaves the paper's verdicts as they are."""
    proposed = (claims.roles(methods.PROPOSED) or [None])[0]
    peers = set(claims.roles(methods.PEER))
    head = ["env", "condition", "peer"]
    for k in compare_mod.MEASURES:
        what = compare_mod.MEASURE_LABELS[k]
        head += [f"{what} IQM [95 % CI]: peer", f"{what} IQM: {label(proposed)}",
                 f"{what}: P({label(proposed)} > peer) [95 % CI]", f"{what}: paired verdict (mean {label(proposed)} − peer)"]
    head += ["slots held: runs"]
    lines, present = [], []
    for (env, condition), summ in summaries.items():
        if proposed not in summ["cells"]:
            continue
        per_run = {m: compare_mod.scores(runs[(env, m, condition)]) for m in summ["cells"]}
        for peer in (m for m in summ["cells"] if m in peers):
            present += [peer] if peer not in present else []
            pair = f"{proposed} vs {peer}"
            if pair not in summ["improvement"]:
                continue
            cells = _pair_cells(summ, per_run, pair)
            row = [env.upper(), condition, label(peer)]
            for k in compare_mod.MEASURES:
                aggs = [summ["aggregates"][m][k] for m in (peer, proposed)]
                row += ["–" if aggs[0] is None else _fmt_interval(aggs[0]["iqm"], *aggs[0]["iqm_ci"]),
                        "–" if aggs[1] is None else fmt_score(aggs[1]["iqm"]), *cells[k]]
            lines.append("| " + " | ".join(row + [_slots_held(runs[(env, peer, condition)])]) + " |")
    if not lines:
        return None
    title = f"Today's peers beside {label(proposed)}: the cell scores of " + " and ".join(label(m) for m in present)
    return title, "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + lines) + f"\n\n{PEERS_NOTE}"


def _slots_held(result: dict) -> str:
    """How many of its slots a set method filled, counted over runs (``records["held"]["mask"]``):
    ``1: 12, 2: 3`` is 12 runs with one policy and 3 with two. A set that collapses to one slot
    in most runs shows here (a peer at DST's nearest treasure). "–" without the records."""
    mask = ((result.get("records") or {}).get("held") or {}).get("mask")
    if mask is None:
        return "–"
    filled = np.asarray(mask, bool).reshape(len(mask), -1).sum(axis=1)
    return ", ".join(f"{k}: {n}" for k, n in enumerate(np.bincount(filled)) if n)


def utility_table(runs, summaries: dict[tuple[str, str], dict]) -> str:
    """Every env, condition and method: the expected and maximum utility loss (Zintgraf et al.
    2015; ``compare.utility_losses``) of the zero-shot value vectors against the exact coverage
    set of the run's layout, mean ± std over runs; "–" where a result holds no coverage set, and
    one line of "every method" for an (env, condition) where none does (the non-stationary
    condition)."""
    lines = ["| env | condition | method | expected utility loss (mean ± std) | maximum utility loss (mean ± std) |",
             "|---|---|---|---|---|"]
    for (env, condition), summ in summaries.items():
        losses = summ["utility_loss"]
        if all(loss is None for loss in losses.values()):  # one line for an (env, condition) with none
            lines.append(f"| {env.upper()} | {condition} | every method | – | – |")
            continue
        for m, loss in losses.items():
            cells = ["–", "–"] if loss is None else [_mean_std(loss["expected"]), _mean_std(loss["maximum"])]
            lines.append(f"| {env.upper()} | {condition} | {label(m)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def selection_table(summaries: dict[tuple[str, str], dict]) -> str:
    """Every env, condition and coverage-set method (``compare.selection_gaps``): how far the
    value its start policies were chosen by lies above what they did zero-shot, on the
    cell-score scale: the mean, and the share of cells more than 0.05 above. Empty when no
    method has slots."""
    lines = []
    for (env, condition), summ in summaries.items():
        for m, gap in summ.get("selection_gap", {}).items():
            if gap is not None:
                lines.append(f"| {env.upper()} | {condition} | {label(m)} | {np.mean(gap):+.2f} | "
                             f"{100 * np.mean(gap > 0.05):.0f} % |")
    if not lines:
        return ""
    return "\n".join(["| env | condition | method | selected-on minus executed, mean | cells above by > 0.05 |",
                      "|---|---|---|---|---|"] + lines)


SELECTION_NOTE = (
    "A coverage-set method starts each test preference w from the slot with the highest w . value, "
    "value measured when the slot was learned; the zero-shot value is what that table then does "
    "greedily under w. OLS's scalar tables act the same under any w, so their gap is rollout "
    "noise in the stationary condition (the layout moves in the other). TLO's values were "
    "measured under TLO's thresholded order at the slot's own training preference, so its gap "
    "is the cost of executing the slot differently from how it was chosen; "
    "`tlo_test_rule=\"tlo\"` (its order at the test preference) widens it (docs/decisions.md).")


PEERS_NOTE = (
    "GPI-LS (Alegre et al. 2023) and MPMOQL-OLS (multi-policy MO Q-learning at OLS's corner weights) "
    "are the tabular methods of today's literature, reimplemented from morl-baselines "
    "(`immorl_jax.methods.gpi_ls`, `methods.mpmoql`): vector Q-learning at each weight their selection "
    "hands out, from zero tables and warm-started from the set's best one, and GPI over the set at a "
    "test preference, so their zero-shot policy is GPI's. They train on the same episode budget, "
    "which is not the same number of env steps (the report's experience table). "
    "The last column counts the policies each run's set holds (number of slots: runs): a set of one "
    "slot starts every preference from the same policy, whatever the preference. "
    "They are in no claim; `benchmarks/peers.py` checks them against morl-baselines itself.")


UTILITY_NOTE = (
    "Against the exact convex coverage set of the run's layout (`oracle.coverage_set`, over "
    "`oracle.weight_grid(M)`: 11 weights for two objectives, 66 for three), with the method's "
    "zero-shot value vectors (the policies it started the test preferences from) as its values, "
    "in reward units; 0 means it holds an optimal policy for every weight. Non-stationary: – , "
    "the layout moves during the test phase, so no one coverage set is exact for all its "
    "preferences.")


def quality_tables(runs, summaries: dict[tuple[str, str], dict] | None = None) -> list[tuple[str, str]]:
    """``[(title, markdown)]`` (SPEC 7; docs/scores.md): the zero-shot and the adapted cell scores
    (``score_table``), the probability of improvement and paired verdicts between methods
    (``improvement_table``) and the utility losses (``utility_table``); each table with its notes
    below it. ``summaries``: ``score_summaries(runs)``, computed here when not given. Empty when
    no result has cell scores."""
    summaries = score_summaries(runs) if summaries is None else summaries
    if not summaries:
        return []
    out = []
    titles = {"zero_shot": "Zero-shot cell scores: the greedy value of the start policies (no learning)",
              "adapted": "Adapted cell scores: the greedy value after the 250 episodes of continued learning"}
    for k in compare_mod.MEASURES:
        notes = _score_notes(summaries, k)
        if k == "zero_shot" and trade_off_line(runs):
            notes = f"{trade_off_line(runs)} {notes}".strip()
        out.append((titles[k], score_table(runs, summaries, k) + (f"\n\n{notes}" if notes else "")))
    out.append(("Probability of improvement and paired verdicts between methods, on the cell scores",
                improvement_table(runs, summaries)
                + f"\n\nPaired verdict: margin {claims.margin_words('zero_shot_score')}, alpha {ALPHA}."))
    peers = peers_section(runs, summaries)
    if peers:
        out.append(peers)
    out.append(("Utility loss against the exact coverage set (stationary)", utility_table(runs, summaries)
                + f"\n\n{UTILITY_NOTE}"))
    selection = selection_table(summaries)
    if selection:
        out.append(("Selection against execution: what the start policies were chosen by, and what they did",
                    selection + f"\n\n{SELECTION_NOTE}"))
    return out
