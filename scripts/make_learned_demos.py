"""Generate the bundled demonstrations for learned corrections (``demos/learned/``).

For each task of TASKS:

- ``demos/learned/TASK_varied.yaml``: the bundled task (``tasks/TASK.yaml``) with its
  variability drawn per trial (VARIED: along a few directions only), hand-set scales;
- ``demos/learned/TASK_learned.yaml``: the same with ``corrections.learned`` on the
  segments of LEARNED (their scales stay the upper bounds);
- ``demos/learned/TASK/trialN.demo.csv``: csa.demo/1 files from corrective-condition
  runs of the simulated expert on the varied task, trials 1..N_DEMOS, the participant
  (reaction delay, gain, noise) varied with the trial, turned into demonstrations by
  ``csa demos from-runs`` (:func:`csa_cli.demos.demos_from_runs`).

``csa learn demos/learned/TASK_learned.yaml --demo demos/learned/TASK/*.demo.csv`` learns
from them. Run: ``python scripts/make_learned_demos.py [TASK ...]`` (the simulation:
several minutes). Deterministic.
"""

from __future__ import annotations

import copy
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from csa_cli.demos import demos_from_runs  # noqa: E402
from csa_cli.learn import learn_task  # noqa: E402
from csa_cli.operators.expert import ExpertConfig  # noqa: E402
from csa_cli.run import RunOptions, run_task  # noqa: E402

OUT = ROOT / "demos" / "learned"
N_DEMOS = 10
#: Per task: the variabilities' fields drawn per trial (name -> field -> distribution).
VARIED = {
    "rivets": {
        name: {"offset": {"uniform": {"low": [-0.003, -0.003, 0.0], "high": [0.003, 0.003, 0.0]}}}
        for name in ("hole_1", "hole_2", "hole_3")
    },
    "polishing": {
        "marked": {"center_uv": {"uniform": {"low": [0.46, 0.60], "high": [0.54, 0.63]}}},
    },
}
#: Per task: the segments that learn their corrections, and the variables they learn.
LEARNED = {
    "rivets": {f"{s}_{k}": ["x", "y", "z"] for s in ("transfer", "insert") for k in (1, 2, 3)},
    "polishing": {f"circle_{k}": ["u", "v", "force"] for k in (1, 2, 3)},
}
TASKS = tuple(VARIED)


def participant(trial: int) -> ExpertConfig:
    """A simulated participant per trial: reaction delay, gain and noise vary."""
    delay = 0.2 + 0.05 * (trial % 4)
    gain = 0.97 + 0.02 * (trial % 3)
    noise = 0.02 + 0.01 * (trial % 2)
    return ExpertConfig(reaction_delay=delay, gain=gain, noise=noise, seed=trial)


def task_docs(task: str) -> tuple[dict, dict]:
    """The varied (hand-set) and the learned task documents of a bundled task."""
    doc = yaml.safe_load((ROOT / "tasks" / f"{task}.yaml").read_text())
    doc["surface"] = "../../surfaces/" + Path(doc["surface"]).name
    doc["workpiece"]["mesh"] = "../../surfaces/" + Path(doc["workpiece"]["mesh"]).name
    doc["description"] = doc["description"] + " (Varied per trial, for learned corrections.)"
    for v in doc["variability"]:
        v.update(copy.deepcopy(VARIED[task].get(v["name"], {})))
    learned = copy.deepcopy(doc)
    for seg in learned["segments"]:
        if seg["name"] in LEARNED[task]:
            seg["corrections"]["learned"] = {"variables": LEARNED[task][seg["name"]]}
    return doc, learned


def write_yaml(path: Path, doc: dict) -> None:
    path.write_text(yaml.safe_dump(doc, sort_keys=False, width=100))


def make(task: str, n_demos: int = N_DEMOS) -> None:
    varied, learned = task_docs(task)
    OUT.mkdir(parents=True, exist_ok=True)
    write_yaml(OUT / f"{task}_varied.yaml", varied)
    write_yaml(OUT / f"{task}_learned.yaml", learned)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = tmp / f"{task}.model"
        learn_task(OUT / f"{task}_varied.yaml", model)
        runs = []
        for trial in range(1, n_demos + 1):
            run_dir = tmp / f"trial{trial}"
            opts = RunOptions(
                condition="corrective", operator="expert", expert=participant(trial),
                trial=trial, formats=("mcap",),
            )  # fmt: skip
            s = run_task(model, run_dir, opts)
            print(f"{task} trial {trial}: {s['status']}, total {s['total_time_s']:.1f} s, "
                  f"passed {s['passed']}", flush=True)  # fmt: skip
            runs.append(run_dir)
        out = demos_from_runs(runs, OUT / task)
        print(f"{task}: {len(out['demos'])} demonstrations, {out['samples']} samples")


if __name__ == "__main__":
    for name in sys.argv[1:] or TASKS:
        make(name)
