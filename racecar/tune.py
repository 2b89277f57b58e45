"""Search config keys with Optuna: Table I's worst score, under the safety constraints.

    racecar tune SPACE.toml                          20 trials into sqlite:///tune.db
    racecar tune SPACE.toml --trials 50 --workers 2 --study steering --plot tune-out
    racecar tune SPACE.toml --storage postgresql://user@host/db   (the same on every machine)

Each trial runs the seed suite's rows and a fixed sweep subset with one config
(`racecar.tune_objective`), the keys and ranges coming from the space file
(`racecar.tune_space`). The constraints are Optuna's (`Trial.set_constraint`, which replaced
`constraints_func` in Optuna 5): TPE samples away from infeasible trials, which still complete
with their score, so it learns where the boundary is; pruning them would teach it nothing.
Trial 0 of a new study is the `best` preset itself, enqueued, so the comparison with `best` is
measured. The study lives in `--storage` (any Optuna database URL): running the command again
continues it, and processes on several machines sharing one database share the study. At the
end: the best feasible searched trial as a config snippet and as a diff against `best`, and
whether it is no worse than `best` on every constraint. Exit 0 when a feasible searched trial
exists, 1 when none does, 2 for a bad space or argument. Needs the `tune` extra (Optuna);
`--plot` also the `plot` extra.

This module owns the study and the command line; it does not run simulations itself.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from racecar.config import default_config_path, load_config
from racecar.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, ConfigError
from racecar.tune_space import Dimension, Space, diff, load_space, reference_values, snippet, \
    trial_table

if TYPE_CHECKING:  # the simulator is imported when a study runs, not by every racecar command
    from racecar.sim.suite import Job

DEFAULT_STORAGE = "sqlite:///tune.db"
REFERENCE = "reference"  # user attribute of trial 0: the best preset


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("space", type=Path, metavar="SPACE.toml",
                        help="the keys to search and their ranges (see racecar.tune_space)")
    parser.add_argument("--trials", type=int, default=20, metavar="N",
                        help="trials to run in this invocation (default 20)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="processes each trial's runs are spread over (default 2)")
    parser.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL",
                        help=f"Optuna storage URL (default {DEFAULT_STORAGE}: resumable)")
    parser.add_argument("--study", metavar="NAME", help="study name (default: the space's stem)")
    parser.add_argument("--config", type=Path, metavar="PATH",
                        help="base config: the car and the task (default: the usual config)")
    parser.add_argument("--plot", type=Path, metavar="DIR",
                        help="write the optimisation history and parameter importances to DIR")


def run(args: argparse.Namespace) -> int:
    try:
        import optuna
    except ImportError:
        print("racecar tune: needs Optuna (pip install 'racecar[tune]')", file=sys.stderr)
        return EXIT_CONFIG
    from racecar.tune_objective import tuning_jobs

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        if args.trials < 0 or args.workers < 1:
            raise ConfigError("--trials must be at least 0 and --workers at least 1")
        base = _base_table(args.config)
        space = load_space(args.space, base)
        jobs = tuning_jobs(space.suite_trials, space.suite_rows)
        if args.plot:
            _check_plotting()
        study = open_study(space, base, args.storage, args.study or args.space.stem)
    except ConfigError as err:
        print(f"racecar tune: {err}", file=sys.stderr)
        return EXIT_CONFIG
    print(f"racecar tune: study {study.study_name!r} in {args.storage}; each trial: "
          f"{len(jobs)} suite runs and {space.sweep_count} sweep runs (seed {space.sweep_seed})",
          flush=True)
    optimize(study, space, base, jobs, args.trials, args.workers)
    text, found = report(study, space, base)
    print(text)
    if args.plot:
        for path in plot(study, args.plot):
            print(f"plot: {path}")
    return EXIT_OK if found else EXIT_FAILURE


def _base_table(path: Path | None) -> dict[str, Any]:
    """The car and the task: the config file's table (validated), or the built-in defaults."""
    path = path or default_config_path()
    if path is None:
        return {}
    load_config(path)  # every error names the file and the key
    return tomllib.loads(path.read_text(encoding="utf-8"))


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

    from racecar.tune_objective import CONSTRAINTS, evaluate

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


def _check_plotting() -> None:
    from racecar.sim import plots

    if not plots.available():
        raise ConfigError("--plot needs matplotlib (pip install 'racecar[plot]')")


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
