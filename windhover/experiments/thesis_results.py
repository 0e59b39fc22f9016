"""The stated run behind docs/experiments.md's comparison tables: every experiment at seed 0, stored.

``windhover/experiments/data/thesis_results.json`` holds, per experiment, the metrics of one run
(seed 0, the default comparison, no figures; paper-a with ``sensitivity=true``), the comparison it
was flown with, and when and by which version. The generated sections of docs/experiments.md
(scripts/gen_docs.py markers, ``windhover.experiments.thesis_results:FUNCTION``) are the claims of
:mod:`windhover.experiments.thesis_claims` judged on those numbers, and paper-a's sensitivity table.

Regenerate (paper-a alone, with its 23 sensitivity variants, took 23 minutes on a loaded 2-core box)::

    python3 -m windhover.experiments.thesis_results [NAME ...]   # re-run and store
    python3 scripts/gen_docs.py                                  # rewrite the generated sections
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from windhover.experiments import thesis_claims as T

RESULTS_FILE = Path(__file__).resolve().parent / "data" / "thesis_results.json"
EXPERIMENTS = ("paper-a", "paper-b", "paper-c", "paper-e-gust", "paper-e-crosswind", "paper-f")
SEED = 0


def load(path: Path = RESULTS_FILE) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no stored results; run "
                                "python3 -m windhover.experiments.thesis_results") from None


def options(name: str) -> dict[str, Any]:
    """The options of the stated run of ``name``."""
    return {"figures": False, **({"sensitivity": True} if name == "paper-a" else {})}


def run(names: tuple[str, ...] = EXPERIMENTS, path: Path = RESULTS_FILE) -> dict[str, Any]:
    """Run ``names`` at seed 0 and store their metrics into ``path`` (other entries kept)."""
    from windhover import __version__
    from windhover.experiments import registry

    store = load(path) if path.exists() else {}
    with tempfile.TemporaryDirectory(prefix="thesis-results-") as tmp:
        for name in names:
            result = registry.run(name, seed=SEED, out_dir=Path(tmp) / name, **options(name))
            store[name] = {"seed": SEED, "options": options(name), "compare": result.metadata.get("compare"),
                           "version": __version__,
                           "time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                           "metrics": result.metrics}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(store, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return store


def comparison_markdown(name: str) -> str:
    """The comparison table of ``name`` from the stored run."""
    e = load()[name]
    head = (f"Stated run: seed {e['seed']}, options {json.dumps(e['options'])}, version {e['version']}, "
            f"{e['time'][:10]} (`python3 -m windhover.experiments.thesis_results {name}`).\n\n")
    return head + T.markdown(name, e["metrics"], e["compare"])


def paper_a() -> str:
    return comparison_markdown("paper-a")


def paper_b() -> str:
    return comparison_markdown("paper-b")


def paper_c() -> str:
    return comparison_markdown("paper-c")


def paper_e_gust() -> str:
    return comparison_markdown("paper-e-gust")


def paper_e_crosswind() -> str:
    return comparison_markdown("paper-e-crosswind")


def paper_f() -> str:
    return comparison_markdown("paper-f")


def paper_a_sensitivity() -> str:
    """Paper A's sensitivity table (windhover/experiments/paper_a_sensitivity.py) from the stored run."""
    from windhover.experiments import paper_a_sensitivity as S

    return S.markdown(load()["paper-a"]["metrics"]["sensitivity"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python3 -m windhover.experiments.thesis_results",
                                description="run the experiments at seed 0 and store the numbers the docs' "
                                            "comparison tables are generated from")
    p.add_argument("names", nargs="*", metavar="NAME",
                   help=f"experiments to re-run (default all: {', '.join(EXPERIMENTS)})")
    args = p.parse_args(argv)
    bad = [n for n in args.names if n not in EXPERIMENTS]
    if bad:
        p.error(f"NAME {bad[0]!r}: not one of {', '.join(EXPERIMENTS)}")
    run(tuple(args.names) or EXPERIMENTS)
    print(f"{RESULTS_FILE} written; now run python3 scripts/gen_docs.py", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
