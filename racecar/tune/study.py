"""The Optuna study behind `racecar tune`: opened (trial 0 the `best` preset), run trial by
trial on the suite and sweep objective (`racecar.tune.objective`), reported (the best feasible
trial as a snippet and a diff against `best`) and drawn.

Owns the study only: the command line is `racecar.tune.cli`'s, the runs the simulator's.
Optuna is imported by the caller (`racecar.tune.cli`), which tells the user when it is missing.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from racecar.errors import ConfigError, install_hint
from racecar.tune.space import (
    Dimension,
    Space,
    diff,
    reference_values,
    snippet,
    trial_table,
)

if TYPE_CHECKING:  # the simulator is imported when a study runs, not by every racecar command
    from racecar.sim.suite import Job

REFERENCE = "reference"  # user attribute of trial 0: the best preset


def open_study(space: Space, base: dict[str, Any], storage: str, name: str) -> Any:
    """Create or continue the study; a new one gets the `best` preset as trial 0."""
    import optuna
    from sqlalchemy.exc import SQLAlchemyError

    try:
        study = optuna.create_study(storage=storage, study_name=name, direction="maximize",
                                    load_if_exists=True)
    except (ImportError, SQLAlchemyError) as err:  # no driver, a bad URL, no such server or file
        raise ConfigError(f"--storage {storage}: {str(err).splitlines()[0]}") from None
    # Trials of one study must be comparable: the same space over the same car and task.
    described = json.dumps({**space.describe(), "base": base}, sort_keys=True, default=str)
    stored = study.user_attrs.get("space")
    if stored is None:
        study.set_user_attr("space", described)
        study.enqueue_trial(reference_values(space.dimensions, base), user_attrs={REFERENCE: True},
                            skip_if_exists=True)  # two machines starting the study at once
    elif stored != described:
        raise ConfigError(f"study {name!r} in {storage} was made with another space or base "
                          "config: give a new --study name")
    return study


def _suggest(trial: Any, dim: Dimension) -> Any:
    if dim.kind == "choice":
        return trial.suggest_categorical(dim.key, list(dim.choices))
    if dim.kind == "int":
        return trial.suggest_int(dim.key, int(dim.low), int(dim.high), step=int(dim.step or 1))
    return trial.suggest_float(dim.key, float(dim.low), float(dim.high),
                               step=None if dim.step is None else float(dim.step),
                               log=dim.kind == "log")


def optimize(study: Any, space: Space, base: dict[str, Any], jobs: list[Job], trials: int,
             workers: int) -> None:
    """Run `trials` trials; each prints one line to stderr as it ends."""
    import optuna

    from racecar.tune.objective import CONSTRAINTS, evaluate

    def objective(trial: optuna.Trial) -> float:
        values = {dim.key: _suggest(trial, dim) for dim in space.dimensions}
        try:
            table = trial_table(base, values)
        except ConfigError as err:  # a combination the loader's cross-key rules refuse
            trial.set_user_attr("config_error", str(err))
            raise optuna.TrialPruned(str(err)) from None
        result = evaluate(table, jobs, space.sweep_count, space.sweep_seed, workers)
        for key, value in result.as_attrs().items():
            trial.set_user_attr(key, value)
        for key in CONSTRAINTS:  # Optuna's constrained optimisation: feasible when all <= 0
            trial.set_constraint(key, result.constraints[key])
        state = "feasible" if result.feasible else "infeasible: " + ", ".join(
            f"{k} {v}" for k, v in result.constraints.items() if v > 0)
        print(f"trial {trial.number}: worst Table I score {result.worst_score:.4f}, {state}",
              file=sys.stderr, flush=True)
        return result.worst_score

    with warnings.catch_warnings():
        # Trial 0 is best's values even where they lie outside a range: expected, not news.
        warnings.filterwarnings("ignore", message="Fixed parameter")
        study.optimize(objective, n_trials=trials)


def _measured(study: Any) -> list[Any]:
    import optuna

    return [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if t.constraints]


def _feasible(trial: Any) -> bool:
    return all(v <= 0 for v in trial.constraints.values())


def _line(trial: Any) -> str:
    c = {k: int(v) for k, v in trial.constraints.items()}
    return (f"worst Table I score {trial.value:.4f}; {c['collisions_preventable']} preventable "
            f"collisions, {c['false_stops']} false stops in the sweep; Table II rows out "
            f"{c['table_ii_out']}, Table III rows out {c['table_iii_out']}")


def report(study: Any, space: Space, base: dict[str, Any]) -> tuple[str, bool]:
    """The study's outcome as text, and whether a feasible searched trial was found."""
    trials = _measured(study)
    reference = next((t for t in trials if t.user_attrs.get(REFERENCE)), None)
    searched = [t for t in trials if not t.user_attrs.get(REFERENCE)]
    feasible = [t for t in searched if _feasible(t)]
    lines = [f"{len(trials)} trials measured in all, {len(searched)} searched, "
             f"{len(feasible)} of them feasible"]
    if reference is not None:
        lines.append(f"trial {reference.number} (the best preset): {_line(reference)}")
        for row in reference.user_attrs["out_rows"]:
            lines.append(f"  best preset out of bounds: {row}")
    if not feasible:
        lines.append("no feasible setting found in the space")
        return "\n".join(lines), False
    top = max(feasible, key=lambda t: t.value)
    lines.append(f"best feasible trial: {top.number}: {_line(top)}")
    if reference is not None:
        ref = reference.constraints
        worse = [k for k, v in top.constraints.items() if v > ref[k]]
        verdict = "yes" if not worse else "no (worse: " + ", ".join(worse) + ")"
        lines.append(f"no worse than best on every constraint: {verdict}; worst Table I score "
                     f"{top.value:.4f} against best's {reference.value:.4f} "
                     f"({top.value - reference.value:+.4f})")
    lines += ["", "config snippet:", snippet(top.params).rstrip(), "", "diff against best:",
              *diff(top.params, reference_values(space.dimensions, base))]
    return "\n".join(lines), True


def check_plotting() -> None:
    from racecar.sim import plots

    if not plots.available():
        raise ConfigError(f"--plot needs matplotlib ({install_hint('plot')})")


def plot(study: Any, folder: Path) -> list[Path]:
    """Optuna's optimisation history and parameter importances as PNG files in `folder`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Optuna marks its matplotlib backend experimental
        for name, draw in (("history", ovm.plot_optimization_history),
                           ("importances", ovm.plot_param_importances)):
            try:
                ax = draw(study)
            except (ValueError, RuntimeError) as err:  # e.g. importances of under 2 trials
                print(f"racecar tune: no {name} plot: {err}", file=sys.stderr)
                continue
            path = folder / f"tune_{name}.png"
            ax.figure.tight_layout()
            ax.figure.savefig(path, dpi=120)
            plt.close(ax.figure)
            written.append(path)
    return written
