"""OUT/report.md from metrics.json's dict: one function per section of the report.

Every section reads only ``metrics.json``'s dict (``render_report(json.load(...))`` rebuilds a
report), and the thesis's Tables 5.1 / 5.2 stand beside ours only when the columns are the
thesis's (the four environments; 10/20/30/45 m).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flymimic.drone.benchmark.profiles import ENVIRONMENTS, THESIS_TABLE_5_1, THESIS_TABLE_5_2

KINDS = ("closed_loop", "no_synthetic")  # with Algorithm 1, and the ablation without it
BASELINES = ("expert", "threshold")  # the rows that are not learned


def _cell(c: dict[str, Any]) -> str:
    lo, hi = c["ci95"]
    return f"{100 * c['success_rate']:.0f}% [{100 * lo:.0f}–{100 * hi:.0f}]"


def _header(first: str, columns: list[str]) -> list[str]:
    return [f"| {first} | " + " | ".join(columns) + " |", "|---|" + "---:|" * len(columns)]


def _rate_table(
    table: dict[str, Any],
    columns: list[str],
    header: list[str],
    thesis: dict[str, tuple[int, ...]] | None = None,
) -> list[str]:
    lines = _header("policy", header)
    for arch, row in table.items():
        lines.append(f"| {arch} | " + " | ".join(_cell(row[c]) for c in columns) + " |")
    if thesis:
        lines += ["", "The thesis (real drone, same protocol): ", "", *_header("policy", header)]
        lines += [
            f"| {a} | " + " | ".join(f"{v}%" for v in vals) + " |"
            for a, vals in thesis.items()
            if a in table
        ]
    return lines


def _learning_rate(overrides: list[str]) -> str:
    """Which learning rates the cores trained at: Table 4.1's own, unless ``train.lr`` is set
    for them all (the decay stays each one's own unless ``train.lr_decay`` is set too)."""
    lr = [o.split("=", 1)[1] for o in overrides if o.startswith("train.lr=")]
    decay = any(o.startswith("train.lr_decay=") for o in overrides)
    if not lr:
        return "learning rate" + ("" if decay else " and its decay") + " per core: Table 4.1's; "
    return (
        f"learning rate {lr[-1]} for every core" + ("" if decay else ", decay Table 4.1's") + "; "
    )


def _training_recipe(r: dict[str, Any]) -> str:
    """What the policies were trained on and for how long."""
    p, tp, target = r["config"]["profile"], r["config"]["train_profile"], r["config"]["target"]
    train_env = p.get("train_env", "training_woods")  # absent from runs before the field
    text = (
        f"Trained on {p['collect_flights']} expert long runs in {train_env} (+ their per-target "
        f"slices; labels: {p.get('labels', 'imu')}) with the `{p['train']}` training profile "
        f"({tp['height']}x{tp['width']} frames; overrides {p['train_overrides'] or 'none'}; "
        + _learning_rate(p["train_overrides"])
    )
    finetune_epochs, seeds = (
        p["finetune_epochs"] or tp["finetune_epochs"],
        p["seeds"] or tp["seeds"],
    )
    if p.get("pretrain", True):
        return text + (
            f"epochs {p['epochs'] or tp['epochs']} + {finetune_epochs}, seeds {seeds}), "
            f"fine-tuned on the {target}. "
        )
    return text + (
        f"no first phase: {finetune_epochs} epochs on the {target}'s slices and "
        f"Algorithm 1's sequences of it, seeds {seeds}). "
    )


def _dagger_recipe(p: dict[str, Any]) -> str:
    if not p.get("dagger_rounds"):
        return ""
    lr = f" at lr {p['dagger_lr']:g}" if p.get("dagger_lr") is not None else ""
    return (
        f"Then **DAgger** (ours, beyond the thesis): {p['dagger_rounds']} rounds, each "
        f"{p['dagger_flights']} flights in {p.get('train_env', 'training_woods')} labelled by the "
        f"expert and {p['dagger_steps']} fine-tuning steps{lr}; the tables fly the policy "
        "whose own flights went best (round 0 is the cloned policy: behaviour cloning's score). "
    )


def _head_recipe(p: dict[str, Any]) -> str:
    if not p["shared_head"]:
        return "Every architecture trains its own CNN head end to end. "
    return (
        f"Every architecture trains its core on the frozen CNN head of one `{p['shared_head']}` "
        f"policy trained end to end ({p['head_epochs']} + {p['head_finetune_epochs']} epochs, "
        f"overrides {p['head_overrides']}; row `{p['shared_head']}_head`; one head with and one "
        "without Algorithm 1), so the architectures differ only in their cores here, and their "
        "saliency maps are the shared head's. "
    )


def _intro(r: dict[str, Any]) -> list[str]:
    p, sec = r["config"]["profile"], r["config"]["seconds"]
    text = (
        _training_recipe(r)
        + _dagger_recipe(p)
        + _head_recipe(p)
        + f"Success rates with 95 % Wilson intervals; n = {p['flights']} flights per cell "
        f"({p['range_flights']} per distance in the range test) is small: intervals of two rows "
        "that overlap do not separate them. Seconds per stage: "
        + ", ".join(f"{k} {v:.0f}" for k, v in sec.items())
        + "."
    )
    return [f"# Drone benchmark ({p['name']} profile)", "", text]


def _tables(r: dict[str, Any]) -> list[str]:
    """Tables 5.1 and 5.2 and the ablation without Algorithm 1."""
    p = r["config"]["profile"]
    envs = list(p["envs"])
    dists = [f"{d:g}" for d in p["range_distances"]]
    thesis_5_1 = dict(THESIS_TABLE_5_1) if envs == list(ENVIRONMENTS) else None
    thesis_5_2 = THESIS_TABLE_5_2 if dists == ["10", "20", "30", "45"] else None
    return [
        "",
        "## Table 5.1: closed-loop success from ~10 m",
        "",
        *_rate_table(r["closed_loop"], envs, envs, thesis_5_1),
        "",
        f"## Table 5.2: range test in {p['range_env']}",
        "",
        *_rate_table(r["range"], dists, [f"{d} m" for d in dists], thesis_5_2),
        "",
        "## Without closed-loop augmentation (Algorithm 1 left out of training)",
        "",
        *(
            _rate_table(r["no_synthetic"], envs, envs)
            if r["no_synthetic"]
            else ["Not run (`--no-synthetic-archs` named no architecture)."]
        ),
    ]


def _versus(cell: dict[str, Any], baseline: dict[str, Any]) -> str:
    """A learned cell against the baseline's: the difference in points, marked where the 95 %
    intervals do not overlap (clearly better or worse)."""
    diff = 100 * (cell["success_rate"] - baseline["success_rate"])
    mark = " ▲" if cell["ci95"][0] > baseline["ci95"][1] else ""
    mark = " ▼" if cell["ci95"][1] < baseline["ci95"][0] else mark
    return f"{diff:+.0f}{mark}"


def beats_threshold(table: dict[str, Any], baseline: dict[str, Any]) -> dict[str, list[str]]:
    """Per learned row of ``table``, the columns where its success rate is above ``baseline``'s
    (the threshold row's cells, same columns)."""
    return {
        arch: [c for c, cell in row.items() if cell["success_rate"] > baseline[c]["success_rate"]]
        for arch, row in table.items()
        if arch not in BASELINES
    }


def _threshold(r: dict[str, Any]) -> list[str]:
    """Every learned row against the colour-threshold baseline (absent from older metrics)."""
    if "threshold" not in r["closed_loop"]:
        return []
    tables = [  # the ablation flew the same starts as Table 5.1, so it meets the same baseline
        ("Table 5.1", r["closed_loop"], r["closed_loop"]["threshold"]),
        ("Table 5.2", r["range"], r["range"]["threshold"]),
        ("without Algorithm 1", r["no_synthetic"], r["closed_loop"]["threshold"]),
    ]
    tables = [t for t in tables if t[1]]  # an ablation not run has no rows to compare
    lines = [
        "",
        "## Against the colour-threshold baseline",
        "",
        "The `threshold` row flies towards the largest blob of the chair's red with a hand-set "
        "control law (policies/threshold.py): pixels only, no learning. A learned policy has "
        "learned something the task needs only where it beats it. Per cell, the learned row's "
        "success minus the baseline's, in points (▲ / ▼: the 95 % intervals do not overlap).",
    ]
    for title, table, baseline in tables:
        columns = list(baseline)
        lines += ["", f"{title}:", "", *_header("policy", columns)]
        beats = beats_threshold(table, baseline)
        for arch in beats:
            cells = " | ".join(_versus(table[arch][c], baseline[c]) for c in columns)
            lines.append(f"| {arch} | {cells} |")
        everywhere = [a for a, cols in beats.items() if len(cols) == len(columns)]
        anywhere = [a for a, cols in beats.items() if cols]
        lines += [
            "",
            f"Above the baseline in every column: {', '.join(everywhere) or 'none'}; "
            f"in at least one: {', '.join(anywhere) or 'none'}.",
        ]
    return lines


def _outcomes(r: dict[str, Any]) -> list[str]:
    lines = [
        "",
        "## Outcomes (Table 5.1 flights)",
        "",
        "Outcomes of each flight, and how many came within the 2 m success radius at all "
        "(held or not).",
        "",
        "| policy | env | success | lost target | timeout | crash | within 2 m |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for arch, row in r["closed_loop"].items():
        for env, c in row.items():
            o = c["outcomes"]
            lines.append(
                f"| {arch} | {env} | {o['success']} | {o['lost_target']} | {o['timeout']} | "
                f"{o['crash']} | {c['reached_radius']} |"
            )
    return lines


def _lookalike_table(table: dict[str, Any]) -> list[str]:
    """Successes split by whether a look-alike of the target was in the first frame, for the
    environments where any flight began so (lookalike.py); empty when none did."""
    envs = [
        e
        for e in next(iter(table.values()), {})
        if any(row[e].get("lookalike_starts", {}).get("flights") for row in table.values())
    ]
    if not envs:
        return []
    lines = [
        "",
        "## Flights that began with a look-alike of the target in view",
        "",
        "A distractor of the target's type and colour (any size: from one camera size trades "
        "against distance) in the first frame. Per environment, successes of the flights with "
        "such a twin in view, then of those without (with · without).",
        "",
        *_header("policy", envs),
    ]
    for arch, row in table.items():
        cells = []
        for e in envs:
            c, t = row[e], row[e].get("lookalike_starts")
            if t is None:
                cells.append("–")
                continue
            without = (c["outcomes"]["success"] - t["successes"], c["flights"] - t["flights"])
            cells.append(f"{t['successes']}/{t['flights']} · {without[0]}/{without[1]}")
        lines.append(f"| {arch} | " + " | ".join(cells) + " |")
    return lines


def _training(r: dict[str, Any]) -> list[str]:
    lines = [
        "",
        "## Training",
        "",
        "| policy | closed-loop aug. | seconds | pretrain loss | fine-tune loss |",
        "|---|---|---:|---:|---:|",
    ]
    heads = r["training"]["shared_heads"]
    trained = [(f"{a}_head", t) for kind in KINDS for a, t in heads.get(kind, {}).items()]
    trained += [(a, t) for kind in KINDS for a, t in r["training"][kind].items()]
    for arch, t in trained:
        first = "–" if t["pretrain_train_loss"] is None else f"{t['pretrain_train_loss']:.4f}"
        lines.append(
            f"| {arch} | {'yes' if t['closed_loop'] else 'no'} | {t['seconds']:.0f} | {first} | "
            f"{t['finetune_train_loss']:.4f} |"
        )
    return lines


def _dagger_rounds(r: dict[str, Any]) -> list[str]:
    p = r["config"]["profile"]
    train_env = p.get("train_env", "training_woods")
    rounds = [f"round {i}" for i in range(p["dagger_rounds"] + 1)]
    lines: list[str] = []
    for kind, title in zip(KINDS, ("", ", without Algorithm 1"), strict=True):
        rows = r.get("dagger", {}).get(kind)
        if not rows:
            continue
        lines += [
            "",
            f"## DAgger rounds{title} (ours): successes on each round's own flights in {train_env}",
            "",
            "Round 0 is the policy Algorithm 2 trained (behaviour cloning alone); round i the one "
            "after i rounds of fine-tuning on the flights so far. Flights per round: seeds 20000 + "
            "1000 i + k, never the tables' 0-19. The kept policy is the one whose flights went "
            "best (latest on a tie).",
            "",
            "| policy | " + " | ".join(rounds) + " | kept | seconds |",
            "|---|" + "---:|" * (p["dagger_rounds"] + 3),
        ]
        for arch, d in rows.items():
            lines.append(
                f"| {arch} | "
                + " | ".join(f"{k}/{d['flights']}" for k in d["successes"])
                + f" | round {d['selected_round']} | {d['seconds']:.0f} |"
            )
    return lines


def _stress_table(stress: dict[str, Any]) -> str:
    """Final-position divergence (m) at each perturbation's largest severity, per architecture."""
    # keys are severity_key strings ("0.5", "3.25"): compare them as numbers
    archs = [a for a in stress if a != "config"]
    if not archs:
        return "(no architectures)"
    kinds = list(stress[archs[0]])
    top = {k: max(stress[archs[0]][k], key=float) for k in kinds}
    lines = _header("policy", [f"{k} @ {top[k]}" for k in kinds])
    for a in archs:
        cells = [
            f"{stress[a][k][top[k]]['mean']:.3g} ± {stress[a][k][top[k]]['std']:.2g}" for k in kinds
        ]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _stress(r: dict[str, Any]) -> list[str]:
    return [
        "",
        "## Stress test (Figure 5-1)",
        "",
        _stress_source(r["stress"]["config"]),
        "",
        _stress_table(r["stress"]),
        "",
        f"![stress test]({r['figures']['stress']})",
        "",
    ]


def _stress_source(cfg: dict[str, Any]) -> str:
    """Which sequences were perturbed, and how their flights ended."""
    source = cfg.get("source", "expert")
    if source == "expert":
        return f"Perturbed: {len(cfg['runs'])} recorded expert chair slice(s) of the training data."
    seqs = cfg["sequences"]
    flights = [q for qs in seqs.values() for q in qs] if isinstance(seqs, dict) else seqs
    scenes = sorted({q["scene"] for q in flights})
    seeds = sorted({q["seed"] for q in flights})
    outcomes: dict[str, int] = {}
    for q in flights:
        outcomes[q["outcome"]] = outcomes.get(q["outcome"], 0) + 1
    who = (
        "each policy perturbed on its own flights"
        if source == "own"
        else "flown in turn by the policies, every policy perturbed on all of them (the thesis)"
    )
    seed_range = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
    return (
        f"Perturbed: closed-loop protocol flights in {', '.join(scenes)} ({seed_range} in each), "
        f"{who}; the first {cfg['fraction']:.0%} of each flight's frames. "
        f"The {len(flights)} flights ended: "
        + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
        + "."
    )


def _saliency(r: dict[str, Any]) -> list[str]:
    envs = list(r["config"]["profile"]["envs"])
    lines = [
        "## Saliency inside the target's box (VisualBackProp)",
        "",
        "Fraction of saliency mass inside the target's true screen box; in brackets the same "
        "architecture's head untrained (mean over its random initialisations) and the box's share "
        "of the image (what a uniform map would score). Training put attention on the target by "
        "the lift over the untrained head, not over the box's share.",
        "",
        *_header("policy", envs),
    ]
    for arch, row in r["saliency_in_target"].items():
        lines.append(f"| {arch} | " + " | ".join(_saliency_cell(row[e]) for e in envs) + " |")
    if r["figures"].get("saliency"):
        lines += ["", f"![saliency]({r['figures']['saliency']})"]
    return lines


def _saliency_cell(score: dict[str, Any]) -> str:
    """ "trained [untrained u, box a]"; a score without the target in view is "-"."""
    if score.get("in_box") is None:
        return "-"
    untrained = score.get("untrained_in_box")
    base = f"untrained {untrained:.3f}, " if untrained is not None else ""
    return f"{score['in_box']:.3f} [{base}box {score['box_area']:.3f}]"


def _openloop(r: dict[str, Any]) -> list[str]:
    if not r.get("openloop"):
        return []
    p = r["config"]["profile"]
    lines = [
        "",
        f"## Open-loop agreement on the expert's flights ({p['range_env']})",
        "",
        f"Each policy run over the frames of {p['openloop_flights']} expert protocol flights "
        f"(first {p['openloop_seconds']:g} s from ~10 m), against the labels a recording would "
        "hold: correlation / R² per channel, and the delay (steps of 0.1 s) at which the policy's "
        "yaw rate best matches the label's — a policy that copies the drone's own recent turning, "
        "visible as image motion, instead of reacting to the target has a lag of several steps, "
        "and keeps turning past the target in closed loop.",
        "",
        "| policy | vx | vy | vz | yaw rate | yaw lag (steps) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for arch, o in r["openloop"].items():
        cells = " | ".join(
            f"{o[c]['corr']:.2f} / {o[c]['r2']:.2f}" for c in ("vx", "vy", "vz", "omega_z")
        )
        lines.append(f"| {arch} | {cells} | {o['yaw_lag_steps']} (corr {o['yaw_lag_corr']:.2f}) |")
    return lines


def _videos(r: dict[str, Any]) -> list[str]:
    if not r["videos"]:
        return []
    return ["", f"## Flight videos ({r['best']})", ""] + [
        f"- [{Path(v).name}]({v})" for v in r["videos"]
    ]


SECTIONS = (
    _intro,
    _tables,
    _threshold,
    _outcomes,
    lambda r: _lookalike_table(r["closed_loop"]),
    _training,
    _dagger_rounds,
    _stress,
    _saliency,
    _openloop,
    _videos,
)


def render_report(r: dict[str, Any]) -> str:
    """report.md: every section of :data:`SECTIONS` in turn."""
    return "\n".join(line for section in SECTIONS for line in section(r)) + "\n"
