"""``pipeloc tune``: the robot's noise from logs without truth, as a scenario ``localize --scenario`` takes."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import click
import yaml

from ...errors import InputError
from ...filters import NAMES as FILTER_NAMES
from ...flows.localize import scenario_for
from ...flows.parallel import sigterm_unwinds
from ...flows.score import expand_logs
from ...flows.tune import TUNABLE, default_names, tunable, tune
from ...io import atomic_write_bytes, check_output
from ...logs.reader import open_log
from ...scenario import filter_params, load_scenario
from .. import options
from ..render import stderr_console, tune_table


@click.command("tune")
@click.argument("logs", nargs=-1, required=True)
@click.option("--filter", "filter_name", type=click.Choice(FILTER_NAMES), default="hybrid", show_default=True,
              help="The filter whose resulting parameters are shown and written beside the scenario.")
@click.option("--params", default="auto", show_default=True, metavar="NAME,...",
              help="What to estimate: robot keys (" + ", ".join(TUNABLE) + ") or the filter parameters that follow "
                   "them (sigma_psi, sigma_rho, sigma_omega, u_psi). auto: the robot's motion noise as it moves "
                   "(sigma_x, or u_x under eq. 4), sigma_theta, beta_p and beta_n.")
@options.scenario("Start from this scenario instead of the first log's.")
@options.overrides("robot.sigma_x=0.3")
@options.init()
@click.option("--iterations", type=click.IntRange(1, 50), default=5, show_default=True,
              help="Most rounds of Viterbi training (it stops earlier when nothing moves by 2 %).")
@options.workers("Parallel processes over the logs (default: number of CPUs).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="The tuned scenario (YAML).")
@options.force()
def tune_command(logs, filter_name, params, scenario_path, overrides, init, iterations, workers, output, force):
    """Estimate the robot's noise from LOGs, without their ground truth.

    \b
    Viterbi training on the exact grid filter (docs/algorithms.md): find each
    log's most likely path, set the parameters to their maximum-likelihood
    values along it, repeat. Every filter's defaults follow the robot's noise,
    so the tuned scenario fits all of them.

    \b
      pipeloc tune runs/*.mcap -o tuned.yaml
      pipeloc tune robot.mcap --params sigma_psi,sigma_rho,beta_p -o tuned.yaml
      pipeloc localize robot.mcap --scenario tuned.yaml -o robot.est.mcap
    """
    wanted = [p.strip() for p in params.split(",") if p.strip()]
    if not wanted:
        raise InputError("--params: give at least one name, or auto")
    check_output(output, force)
    paths = [p for p in expand_logs(logs) if p != "-"]
    if not paths:
        raise InputError("tune reads each log several times: give files, not -")
    for p in paths:
        if not Path(p).is_file():
            raise InputError("no such file", p)
    if scenario_path is not None:
        base = load_scenario(scenario_path, tuple(overrides))
    else:
        r = open_log(paths[0])
        base = scenario_for(r.metadata, _Spec(tuple(overrides)), paths[0])
        r.close()
    names = default_names(base) if wanted == ["auto"] else tunable(wanted)
    con = stderr_console()
    t0 = time.perf_counter()
    with sigterm_unwinds():
        tuned, history = tune(paths, base, names, init, iterations, workers,
                              progress=lambda row: con.print(f"round {row['round']}: path log-likelihood "
                                                             f"{row['path_log_likelihood']:,.1f}"))
    seconds = time.perf_counter() - t0
    params_of = asdict(filter_params(tuned, filter_name))
    con.print(tune_table(history, names, {k: tuned["robot"][k] for k in names}, filter_name, params_of, seconds))
    robot = tuned["robot"]
    done = ", ".join(f"robot.{k} = {robot[k]:.4g}" for k in names)
    header = (f"# pipeloc tune: {len(paths)} log(s), {len(history)} round(s) of Viterbi training.\n"
              f"# Tuned: {done}.\n"
              f"# With it, the {filter_name} filter runs with: "
              + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params_of.items()) + "\n")
    atomic_write_bytes(output, (header + yaml.safe_dump(tuned, sort_keys=False)).encode(), force=force)


class _Spec:
    """The little of a LocalizeSpec that scenario_for reads."""

    scenario_path = None

    def __init__(self, overrides):
        self.overrides = overrides


COMMANDS = [tune_command]
