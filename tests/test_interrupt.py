"""Ctrl-C (issue 13, item 1) and what stderr shows while optimize runs (item 12).

A real SIGINT goes to a subprocess ``python -m flightval optimize`` at the
moments a user presses Ctrl-C, each timed by the progress line that precedes
it: during the LP, during the heuristic, inside HiGHS's branch and bound, and
a second one while a solver that calls nothing back is still computing. Each
checks the exit status, the one line on stderr, that there is no traceback,
and what summary.json says. validate is interrupted in-process, by a SIGINT
the replay sends itself at a chosen sample, and a real one through the CLI.
Horizons are short (2 s, 100 samples) but for the LP, which needs the
reference's 4 s to be caught solving.
"""

import json
import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from flightval import cli, interrupt, plots
from flightval.aircraft import Simulation
from flightval.errors import FlightvalError
from flightval.optimize import run_optimize
from flightval.runfolder import read_run, read_time_history
from flightval.scenario import load_scenario
from flightval.solve import ProgressPrinter

SHORT = dict(final_time_s=2.0, samples=100, work_limit=20000, time_limit_s=120.0)
INTERRUPTED_LINE = "flightval optimize: interrupted (Ctrl-C) "
#: What the first Ctrl-C prints at once, before the command stops (issue 21, item 3).
STOPPING_LINE = ("flightval optimize: Ctrl-C: stopping after the current solve step and keeping what is finished; "
                 "Ctrl-C again to quit now")


#: A progress line of mld-paper's heuristic with a point of the MILP (not its guide's).
HEURISTIC_LINE = r"\[mld-paper\] +[0-9.]+ s  heuristic -?[0-9]"


@dataclass
class Stopped:
    """A command sent a signal: its exit status, stderr up to the line that timed the signal and after it, stdout."""

    returncode: int
    before: list[str]
    after: list[str]
    stdout: str

    @property
    def stderr(self) -> str:
        return "\n".join(self.before + self.after)


def interrupted(args, when: str, *, delay_s: float = 0.0, second_after_s: float | None = None,
                signum: int = signal.SIGINT) -> Stopped:
    """Run ``python -m flightval ARGS``; send ``signum`` ``delay_s`` after the first stderr line matching ``when``.

    With ``second_after_s``, a second one follows that much later.
    """
    process = subprocess.Popen([sys.executable, "-m", "flightval", *map(str, args)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(300, process.kill)
    watchdog.start()
    lines = queue.Queue()  # a thread reads stderr, so that the signal follows the line it is timed by at once

    def read_stderr():
        for line in process.stderr:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    before = []
    while (line := lines.get()) is not None:
        before.append(line)
        if re.search(when, line):
            break
    else:
        raise AssertionError(f"no stderr line matched {when!r}: {before}")
    time.sleep(delay_s)
    process.send_signal(signum)
    if second_after_s is not None:
        time.sleep(second_after_s)
        process.send_signal(signum)
    stdout = process.stdout.read()
    process.wait()
    watchdog.cancel()
    reader.join()
    after = []
    while (line := lines.get()) is not None:
        after.append(line)
    return Stopped(process.returncode, before, after, stdout)


def one_interrupted_line(stopped: Stopped, stopping_line: str = STOPPING_LINE,
                         interrupted_line: str = INTERRUPTED_LINE) -> str:
    """The line stderr got at once after the signal, then the one it ended with; no traceback anywhere."""
    assert "Traceback" not in stopped.stderr and "KeyboardInterrupt" not in stopped.stderr, stopped.stderr
    assert stopped.after == [stopping_line, stopped.after[-1]], stopped.after
    # the signal handler itself writes the first line (test_handling_...): it comes at once, whatever the load
    assert stopped.after[-1].startswith(interrupted_line), stopped.after
    return stopped.after[-1]


def summary_of(stopped: Stopped) -> tuple[Path, dict]:
    run_dir = Path(re.search(r"run folder (\S+)", stopped.before[0])[1])
    return run_dir, json.loads((run_dir / "summary.json").read_text())


# --- optimize, interrupted at three moments -------------------------------------------------

def test_ctrl_c_during_the_lp_keeps_the_inputs_marks_the_run_and_validate_refuses_it(tmp_path):
    # half a second into the LP's simplex iterations, which the reference on a 1000-sample grid makes last 10 s
    # (2 cores, a loaded machine; the reference's own 500 samples: 1.3 to 2.3 s, too close to a faster machine's
    # half second); a signal before the solve starts would not reach HiGHS's simplex, which is what is tested
    (tmp_path / "fine.toml").write_text(load_scenario().with_overrides(samples=1000).to_toml())
    stopped = interrupted(["optimize", "--scenario", tmp_path / "fine.toml", "--out", tmp_path],
                          r"^constraints: .* built in", delay_s=0.5)
    assert stopped.returncode == interrupt.EXIT_STATUS == 130
    line = one_interrupted_line(stopped)
    assert line.startswith(INTERRUPTED_LINE + "during constraints; kept no solution; not run: mld-paper"), line
    run_dir, summary = summary_of(stopped)
    assert (summary["complete"], summary["interrupted"], summary["interrupted_during"]) == (False, True, "constraints")
    lp, milp = summary["formulations"]["constraints"], summary["formulations"]["mld-paper"]
    assert (lp["status"], lp["solved"], lp["dual_bound_deg"], lp["psi_tf_deg"]) == ("interrupted", False, None, None)
    assert lp["solver"]["message"] == "Interrupted by user"  # HiGHS's simplex stopped, not a solve that failed
    assert (milp["status"], milp["solved"], milp["solver"]) == ("not run", False, None)
    assert summary["errors"] == []
    assert not (run_dir / "constraints.csv").exists()
    with pytest.raises(FlightvalError, match="interrupted run folder .Ctrl-C during constraints, before any "
                                             "formulation had a solution: nothing to replay"):
        read_run(run_dir)
    refused = subprocess.run([sys.executable, "-m", "flightval", "validate", run_dir], capture_output=True, text=True,
                             timeout=120)
    assert refused.returncode == 1 and refused.stderr.count("\n") == 1, refused.stderr
    assert "interrupted run folder" in refused.stderr and "Traceback" not in refused.stderr


def test_ctrl_c_during_the_heuristic_keeps_its_incumbent_with_no_bound_and_validate_flies_it(tmp_path,
                                                                                               short_scenario):
    stopped = interrupted(["optimize", "--scenario", short_scenario, "--out", tmp_path, "--json"],
                          HEURISTIC_LINE)
    assert stopped.returncode == 130
    line = one_interrupted_line(stopped)
    run_dir, summary = summary_of(stopped)
    milp = summary["formulations"]["mld-paper"]
    best = milp["heuristic"]["best_deg"]
    assert line == (f"{INTERRUPTED_LINE}during mld-paper; kept constraints optimal "
                    f"{summary['formulations']['constraints']['objective_deg']:.3f} deg, mld-paper interrupted "
                    f"{best:.3f} deg; {run_dir / 'summary.json'} marks the run interrupted")
    assert summary["formulations"]["constraints"]["status"] == "optimal"
    # HiGHS never started: the heuristic's point, and no bound at all rather than a made-up one
    assert (milp["status"], milp["solved"], milp["objective_deg"]) == ("interrupted", True, best)
    assert (milp["dual_bound_deg"], milp["gap"]) == (None, None)
    assert milp["solver"]["message"] == "not started: interrupted; heuristic's incumbent"
    assert read_time_history(run_dir / "mld-paper.csv").rows == SHORT["samples"] + 1
    printed = json.loads(stopped.stdout)  # --json: one valid object, interrupted included
    assert printed["interrupted"] == line.removeprefix("flightval optimize: ")
    assert (printed["mld-paper"]["status"], printed["mld-paper"]["dual_bound_deg"]) == ("interrupted", None)
    assert not (run_dir / "validation.json").exists()  # Ctrl-C: no replay
    run = read_run(run_dir)
    assert run.interrupted and run.solved == ("constraints", "mld-paper")
    flown = subprocess.run([sys.executable, "-m", "flightval", "validate", run_dir, "--quiet"], capture_output=True,
                           text=True, timeout=120)
    assert flown.returncode == 0, flown.stderr
    assert flown.stderr == (f"validate: {run_dir} was interrupted (Ctrl-C during mld-paper); flying what it solved: "
                            "constraints (optimal), mld-paper (interrupted)\n")
    assert read_run(run_dir).validation()["formulations"]["mld-paper"]["status"] == "ok"


def test_sigterm_stops_optimize_as_a_first_ctrl_c_does_and_the_exit_status_says_which(tmp_path, short_scenario):
    """What scancel, qdel or a batch system's time limit sends: the same clean stop, saying SIGTERM (issue 21)."""
    stopped = interrupted(["optimize", "--scenario", short_scenario, "--out", tmp_path],
                          HEURISTIC_LINE, signum=signal.SIGTERM)
    assert stopped.returncode == 128 + signal.SIGTERM == 143
    line = one_interrupted_line(stopped, "flightval optimize: SIGTERM: stopping after the current solve step and "
                                         "keeping what is finished; a second signal quits now",
                                "flightval optimize: interrupted (SIGTERM) during mld-paper; kept constraints optimal")
    run_dir, summary = summary_of(stopped)
    assert line.endswith(f"; {run_dir / 'summary.json'} marks the run interrupted"), line
    assert (summary["complete"], summary["interrupted"], summary["interrupted_during"], summary["interrupted_by"]) \
        == (False, True, "mld-paper", "SIGTERM")
    assert summary["formulations"]["mld-paper"]["status"] == "interrupted"
    assert read_run(run_dir).solved == ("constraints", "mld-paper")


def test_ctrl_c_inside_highs_stops_branch_and_bound_with_its_incumbent_and_bound(tmp_path, short_scenario):
    # timed on the first progress line with a bound; HiGHS reads the flag at its next callback. Nothing but the
    # Ctrl-C may end this branch and bound: with a work limit of 100000 it once ended by its node or root-callback
    # limit in the moment between that line and the next callback (a loaded machine, 1 run in 5), so the budget is
    # one no run reaches (262403 of 10^7 units in 90 s, measured), the heuristic keeps the 10000 units it needs
    # (6846 used), and the clock's cap is far beyond HiGHS's longest stretch without a callback (15 s measured at
    # the root, 2 threads, a loaded machine) yet inside the watchdog's 300 s
    scenario = load_scenario(short_scenario).with_overrides(work_limit=10**7, heuristic_share=0.001)
    (tmp_path / "bb.toml").write_text(scenario.to_toml())
    stopped = interrupted(["optimize", "--scenario", tmp_path / "bb.toml", "--out", tmp_path, "--time-limit", 240],
                          r"\[mld-paper\] +[0-9.]+ s +incumbent +-?[0-9.]+ +bound +-?[0-9]")
    assert stopped.returncode == 130
    line = one_interrupted_line(stopped)
    assert line.startswith(INTERRUPTED_LINE + "during mld-paper; kept constraints optimal"), line
    run_dir, summary = summary_of(stopped)
    milp = summary["formulations"]["mld-paper"]
    # HiGHS itself stopped (before: a KeyboardInterrupt in its callback, "Solve error", bound 0.0, exit 0)
    assert (milp["status"], milp["solver"]["message"], milp["solved"]) == ("interrupted", "Interrupted by user", True)
    assert milp["objective_deg"] <= milp["heuristic"]["best_deg"] + 1e-9  # HiGHS started from it
    # the bound as HiGHS had it when stopped: at least the one printed before, at most the incumbent
    printed = float(re.search(r"bound +(-?[0-9.]+)", stopped.before[-1])[1])
    assert printed - 5e-4 <= milp["dual_bound_deg"] <= milp["objective_deg"]
    assert milp["dual_bound_deg"] == milp["solver"]["dual_bound"] and milp["gap"] > 0.0
    assert summary["errors"] == [] and summary["interrupted"] is True
    assert read_run(run_dir).solved == ("constraints", "mld-paper")
    # not flown: the heading and the roll-out's final states
    assert re.search(r"mld-paper +-?[0-9.]+ +-?[0-9.]+( +-){4} +[0-9.]+ +interrupted", stopped.stdout), stopped.stdout


def test_second_ctrl_c_ends_at_once_while_the_solver_computes_and_leaves_nothing_complete(tmp_path, short_scenario):
    # CasADi's HiGHS calls nothing back: the first Ctrl-C cannot stop its branch and bound (timed on HiGHS's own
    # log line, after the heuristic) before its limit; the second ends it all
    stopped = interrupted(["optimize", "--scenario", short_scenario, "--out", tmp_path, "--solver", "casadi",
                           "--formulation", "mld"], r"^Solving MIP model with:", delay_s=0.2, second_after_s=0.5)
    # ended by the signal's own default action (as a shell shows it: 130), not by the MILP's limit
    assert stopped.returncode == -signal.SIGINT
    assert "Traceback" not in stopped.stderr and "KeyboardInterrupt" not in stopped.stderr
    assert not any(line.startswith(INTERRUPTED_LINE) for line in stopped.after)
    run_dir = Path(re.search(r"run folder (\S+)", stopped.before[0])[1])
    assert not (run_dir / "summary.json").exists()
    with pytest.raises(FlightvalError, match="incomplete run folder .no summary.json"):
        read_run(run_dir)


# --- validate, interrupted ------------------------------------------------------------------

@pytest.fixture(scope="module")
def solved_run(tmp_path_factory, short_scenario):
    """A complete, unvalidated run folder with two solved formulations."""
    scenario = load_scenario(short_scenario).with_overrides(time_limit_s=2.0)
    return run_optimize(scenario, ["both"], out=tmp_path_factory.mktemp("runs"), progress=False).run_dir


def test_ctrl_c_during_a_replay_stops_it_at_the_next_sample_and_the_validation_is_not_complete(
        solved_run, tmp_path, monkeypatch, capsys):
    import shutil

    run_dir = Path(shutil.copytree(solved_run, tmp_path / "run"))
    steps, at_step = [0], 10
    step = Simulation.step

    def pressing_ctrl_c(sim, frames=1):
        steps[0] += 1
        if steps[0] == at_step:
            os.kill(os.getpid(), signal.SIGINT)  # a real SIGINT, at the replay's 10th sample
        step(sim, frames)

    monkeypatch.setattr(Simulation, "step", pressing_ctrl_c)
    capsys.readouterr()
    handler = signal.getsignal(signal.SIGINT)
    status = cli.main(["validate", str(run_dir)])
    out, err = capsys.readouterr()
    assert status == 130
    assert err.splitlines()[-1] == (
        f"flightval validate: interrupted (Ctrl-C); flown: none; stopped: constraints; not flown: mld-paper; "
        f"{run_dir / 'validation.json'} marks the validation interrupted")
    assert "Traceback" not in err and signal.getsignal(signal.SIGINT) is handler
    validation = json.loads((run_dir / "validation.json").read_text())
    assert (validation["complete"], validation["interrupted"]) == (False, True)
    replay = validation["formulations"]["constraints"]
    dt = load_scenario(run_dir / "scenario.toml").dt_s
    assert replay["status"] == "interrupted" and replay["psi_tf_nonlinear_deg"] is None
    assert replay["flown_until_s"] == pytest.approx(at_step * dt)  # the sample under way is finished, no more
    assert read_time_history(run_dir / "constraints_nonlinear.csv").rows == at_step + 1
    assert validation["formulations"]["mld-paper"] == {"status": "not flown"}
    assert validation["figures"] == [] and not (run_dir / "validation_attitude.png").exists()
    with pytest.raises(FlightvalError, match="not validated"):
        read_run(run_dir).validation()
    # the next validation is a new one beside it, and the one a reader gets
    monkeypatch.setattr(Simulation, "step", step)
    assert cli.main(["validate", str(run_dir), "--quiet"]) == 0
    assert read_run(run_dir).validation_dir() == run_dir / "validation-2"
    assert json.loads((run_dir / "validation.json").read_text()) == validation  # left as it was


def test_ctrl_c_during_validate_in_a_subprocess_is_one_line_and_exit_130(solved_run, tmp_path):
    import shutil

    run_dir = Path(shutil.copytree(solved_run, tmp_path / "run"))
    # a real SIGINT, which the process sends itself as mld-paper's replay begins: timed by a line on stderr, it
    # raced the 2 s replay's few tens of milliseconds (a faster machine flies it before the signal arrives)
    sending = ("import os, runpy, signal\n"
               "from flightval import validate\n"
               "replay = validate._replay_formulation\n"
               "def ctrl_c_first(run, folder, name, *rest):\n"
               "    if name == 'mld-paper':\n"
               "        os.kill(os.getpid(), signal.SIGINT)\n"
               "    return replay(run, folder, name, *rest)\n"
               "validate._replay_formulation = ctrl_c_first\n"
               "runpy.run_module('flightval', run_name='__main__')\n")
    done = subprocess.run([sys.executable, "-c", sending, "validate", str(run_dir)], capture_output=True, text=True,
                          timeout=300)
    lines = done.stderr.splitlines()
    flown = lines.index(next(line for line in lines if line.startswith("validate constraints: flown")))
    stopped = Stopped(done.returncode, lines[:flown + 1], lines[flown + 1:], done.stdout)
    assert stopped.returncode == 130
    one_interrupted_line(stopped, STOPPING_LINE.replace("optimize", "validate"),
                         "flightval validate: interrupted (Ctrl-C); flown: constraints; ")
    validation = json.loads((run_dir / "validation.json").read_text())
    assert (validation["complete"], validation["interrupted"]) == (False, True)
    assert validation["formulations"]["constraints"]["status"] == "ok"
    assert validation["formulations"]["mld-paper"]["status"] != "ok"


# --- the mechanism ----------------------------------------------------------------------------

@pytest.fixture
def stop_signals_delivered():
    """Every stop signal as a terminal's session has it: a nohup'd suite inherits SIGHUP ignored, which
    flightval keeps ignored."""
    before = {s: signal.signal(s, signal.SIG_DFL) for s in interrupt.STOP_SIGNALS if s != signal.SIGINT}
    yield
    for s, handler in before.items():
        signal.signal(s, handler)


def test_handling_sets_the_flag_once_makes_the_next_signal_end_the_process_and_restores_the_handlers(
        capfd, stop_signals_delivered):
    before = signal.getsignal(signal.SIGINT)
    with interrupt.handling():
        assert not interrupt.requested()
        interrupt.check("never raised")
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # the handler runs at the next bytecode
        assert interrupt.requested() and interrupt.exit_status() == 130 and interrupt.cause() == "Ctrl-C"
        # the handler itself has written the line: a user sees it at once, not when the step ends
        assert capfd.readouterr().err == f"flightval: Ctrl-C: {interrupt.STOPPING}; Ctrl-C again to quit now\n"
        # a second Ctrl-C, or any other stop signal, ends the process
        assert all(signal.getsignal(s) is interrupt._quit_now for s in interrupt.STOP_SIGNALS)
        with pytest.raises(interrupt.Interrupted, match="during the test"):
            interrupt.check("during the test")
    assert not interrupt.requested() and signal.getsignal(signal.SIGINT) is before


def test_sighup_is_a_ctrl_c_unless_ignored_before_as_nohup_does(capfd, stop_signals_delivered):
    with interrupt.handling("flightval test"):
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(0.01)
        assert interrupt.requested() and interrupt.cause() == "SIGHUP" and interrupt.exit_status() == 129
    assert capfd.readouterr().err == ("flightval test: SIGHUP: stopping after the current solve step and keeping "
                                      "what is finished; a second signal quits now\n")
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with interrupt.handling():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)
            assert not interrupt.requested()
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, before)


def test_a_command_waiting_on_dask_gets_a_keyboard_interrupt_at_the_first_signal_and_its_exit_status(capfd):
    """The sweep's client, which only a KeyboardInterrupt stops waiting."""
    with interrupt.handling("flightval sweep", "cancelling", raise_keyboard_interrupt=True):
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        assert interrupt.exit_status() == 143
    assert capfd.readouterr().err == "flightval sweep: SIGTERM: cancelling; a second signal quits now\n"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_ctrl_c_outside_the_command_line_stops_the_solver_it_interrupts():
    """A notebook's interrupt: KeyboardInterrupt, as before, and no HiGHS left computing in the background."""
    from flightval.pipeline import build_problem
    from flightval.solve import solve
    from flightval.transcription import transcribe

    tr = transcribe(build_problem(load_scenario()).problem, "constraints")  # 2 to 4 s of simplex
    threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()
    with pytest.raises(KeyboardInterrupt):
        solve(tr, "highspy", load_scenario().solver)
    assert not any(t.name == "solver" and t.is_alive() for t in threading.enumerate())
    assert not interrupt.requested()
    assert solve(tr, "highspy", load_scenario().solver).status == "optimal"


# --- stderr while optimize runs (item 12) ---------------------------------------------------------

def test_quiet_prints_nothing_on_stderr_not_even_the_highs_banner(short_scenario, tmp_path):
    done = subprocess.run([sys.executable, "-m", "flightval", "optimize", "--scenario", short_scenario, "--out",
                           tmp_path, "--quiet", "--no-validate", "--time-limit", "1"], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert "Running HiGHS" not in done.stdout


def test_progress_has_the_lp_start_and_end_no_banner_and_no_line_twice(short_scenario, tmp_path):
    done = subprocess.run([sys.executable, "-m", "flightval", "optimize", "--scenario", short_scenario, "--out",
                           tmp_path, "--no-validate"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert "Running HiGHS" not in done.stderr and "Copyright" not in done.stderr  # no banner of HiGHS's own
    start = next(i for i, line in enumerate(lines) if re.match(r"constraints: \d+ variables .* built in", line))
    end = re.fullmatch(r"constraints: optimal, objective (-?[0-9.]+) deg, after ([0-9.]+) s of its 600 s",
                       lines[start + 1])
    assert end, lines
    assert float(end[1]) == pytest.approx(json.loads(next(tmp_path.glob("*/summary.json")).read_text())
                                          ["formulations"]["constraints"]["objective_deg"], abs=5e-4)
    # branch and bound: one line at most every ProgressPrinter.every_s (the last one was printed again at its end)
    times = [float(m[1]) for m in (re.match(r"  \[mld-paper\] +([0-9.]+) s  incumbent", line) for line in lines)
             if m]
    assert times, lines
    assert all(b - a >= ProgressPrinter("x").every_s for a, b in zip(times, times[1:])), times
    assert len(lines) == len(set(lines)), lines
    milp = re.fullmatch(r"mld-paper: (\w+), objective (-?[0-9.]+) deg, bound (\S+)( deg)?, gap (.+), after "
                        r"([0-9.]+) s of its 120 s, \d+ of 20000 work units(; stopped by the clock: not "
                        r"reproducible)?", lines[-1])
    assert milp, lines[-1]
    summary = json.loads(next(tmp_path.glob("*/summary.json")).read_text())["formulations"]["mld-paper"]
    assert milp[1] == summary["status"] and float(milp[2]) == pytest.approx(summary["objective_deg"], abs=5e-4)
    assert milp[5] == (f"{100 * summary['gap']:.2f} %" if summary["gap"] is not None else "-")
    assert math.isfinite(float(milp[6]))


def test_progress_of_a_formulation_is_on_its_clock_and_its_heuristic_lines_only_improve(tmp_path, capsys,
                                                                                         monkeypatch):
    """Issue 21, item 5: HiGHS's lines went back to 0.1 s after the heuristic's, which repeated a value and
    printed "(0 patterns)"; the guide's best, on a problem of its own, is named as the guide's."""
    monkeypatch.setattr(plots, "optimize_figures", lambda *args, **kwargs: {})
    scenario = tmp_path / "short.toml"
    scenario.write_text(load_scenario().with_overrides(final_time_s=1.0, samples=50, binary_block_samples=5)
                        .to_toml())
    status = cli.main(["optimize", "--scenario", str(scenario), "--formulation", "mld-paper", "--work-limit", "6000",
                       "--out", str(tmp_path / "runs"), "--no-validate"])
    lines = capsys.readouterr().err.splitlines()
    assert status == 0, lines
    built = next(i for i, line in enumerate(lines) if line.startswith("mld-paper: ") and " built in " in line)
    progress = [line for line in lines if line.startswith("  [mld-paper]")]
    times = [float(t) for t in re.findall(r"built in ([0-9.]+) s", lines[built])]
    times += [float(re.search(r"([0-9]+\.[0-9]) s\b", line)[1]) for line in progress]
    assert times == sorted(times), progress
    heuristic = [float(m[1]) for m in (re.search(r"\] .*heuristic (-?[0-9.]+)", line) for line in progress) if m]
    assert heuristic and all(b < a for a, b in zip(heuristic, heuristic[1:])), progress
    assert not any(re.search(r"\b0 patterns?\b", line) for line in progress), progress
    laid_out = [re.fullmatch(r"  \[mld-paper\] +([0-9]+\.[0-9]) s  (.+)", line) for line in progress]
    assert all(laid_out), progress  # the time first, where HiGHS's lines have it
    assert any("heuristic's guide (mld-paper, big-m" in m[2] for m in laid_out), progress
    assert any(m[2].startswith("incumbent ") for m in laid_out), progress  # HiGHS's, on the same clock
