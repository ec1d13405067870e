"""Drive time-constant identification (crane_sc.analysis.identify, crane-sc identify) on simulated step responses.

Data come from crane_sim.CranePlant at 100 Hz with the lab's velocity-encoder noise (2 mm/s): the command
steps 0 -> +0.08 -> 0 -> -0.08 -> 0 m/s, 1 s each, small enough that the drive stays below its 3 m/s^2
acceleration limit (0.08 / 0.03 = 2.7 m/s^2).
"""
import csv
import math

import numpy as np
import pytest

from crane_sc.analysis.identify import IdentificationError, fit_time_constant, load_step_csv, simulate_drive
from crane_sc.cli.main import main
from crane_sc.core.params import CraneParams
from crane_sim.plant import CranePlant, PlantConfig, SensorChannel

DT = 0.01


def step_record(tau: float, seed: int = 0, delay_steps: int = 0, step: float = 0.08, noise: float = 2e-3,
                axis: int = 0):
    """(t, command, measured velocity) of one axis; the plant sees the command ``delay_steps`` periods late."""
    p = CraneParams(tau_s=tau) if axis == 0 else CraneParams(tau_l=tau)
    sensors = dict(ds_sensor=SensorChannel(noise)) if axis == 0 else dict(dl_sensor=SensorChannel(noise))
    plant = CranePlant(PlantConfig(params=p, dt=DT, seed=seed, **sensors))
    m = plant.reset((10.0, 5.0, 0.0))
    u = np.repeat([0.0, step, 0.0, -step, 0.0], int(round(1.0 / DT)))
    t, v = [], []
    for k in range(len(u)):
        t.append(m.t_ns * 1e-9)
        v.append(m.ds if axis == 0 else m.dl)
        cmd = u[k - delay_steps] if k >= delay_steps else 0.0
        m = plant.step((cmd, 0.0) if axis == 0 else (0.0, cmd))
    return np.array(t), u, np.array(v)


@pytest.mark.parametrize("tau", [0.03, 0.045])
@pytest.mark.parametrize("seed", [0, 1])
def test_time_constant_recovered_within_a_few_percent(tau, seed):
    fit = fit_time_constant(*step_record(tau, seed))
    # measured errors 0.1-1.7 %, standard errors 0.4-0.8 ms
    assert abs(fit.tau - tau) < 0.03 * tau
    assert abs(fit.tau - tau) < 4.0 * fit.tau_std < 0.1 * tau  # the uncertainty is honest and informative
    assert fit.dead_time < 2e-3  # the plant has none (measured 0-0.25 ms)
    assert fit.rms_residual == pytest.approx(2e-3, rel=0.15)  # the fit leaves only the sensor noise
    assert not fit.warnings


def test_hoist_time_constant_and_no_dead_time_option():
    # tau_l = 20 ms is two samples at 100 Hz and the step must stay below 3 m/s^2 x 20 ms = 0.06 m/s, so the
    # estimate is noisier (standard error 0.55 ms, measured error 1.2 ms): judged by its own uncertainty
    fit = fit_time_constant(*step_record(0.02, 3, axis=1, step=0.05), dead_time=False)
    assert abs(fit.tau - 0.02) < min(4.0 * fit.tau_std, 0.08 * 0.02)
    assert fit.dead_time == 0.0 and math.isnan(fit.dead_time_std)


@pytest.mark.parametrize("tau", [0.03, 0.045])
def test_dead_time_recovered(tau):
    fit = fit_time_constant(*step_record(tau, 2, delay_steps=2))
    assert abs(fit.dead_time - 0.02) < 1.5e-3  # measured 19.6-20.0 ms
    assert abs(fit.tau - tau) < 0.03 * tau


def test_model_matches_the_analytic_step_response():
    h, tau, td = 0.01, 0.03, 0.0137
    u = np.r_[0.0, np.ones(99)]  # command 1 from t = h on
    v = simulate_drive(h, u, tau, td, 0.0)
    t = h * np.arange(100)
    want = np.where(t > h + td, 1.0 - np.exp(-(t - h - td) / tau), 0.0)
    assert np.max(np.abs(v - want)) < 1e-12


def test_saturating_steps_are_flagged():
    fit = fit_time_constant(*step_record(0.03, step=0.5))  # asks for 16.7 m/s^2
    assert fit.warnings and "acceleration limit" in fit.warnings[0]


def test_bad_records_are_refused():
    t, u, v = step_record(0.03)
    with pytest.raises(IdentificationError, match="uniform"):
        fit_time_constant(np.r_[t[:100], t[100:] + 0.003], u, v)
    with pytest.raises(IdentificationError, match="never changes"):
        fit_time_constant(t, np.zeros_like(u), v)
    bad = v.copy()
    bad[7] = np.nan
    with pytest.raises(IdentificationError, match="NaN"):
        fit_time_constant(t, u, bad)
    with pytest.raises(IdentificationError):
        fit_time_constant(t[:5], u[:5], v[:5])


def _write(path, t, u, v, names=("t", "command", "velocity")):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows(zip(t, u, v))


def test_cli_identify(tmp_path, capsys):
    path = tmp_path / "step.csv"
    _write(path, *step_record(0.045, 5))
    t, u, v = load_step_csv(str(path))
    assert len(t) == 500
    assert main(["identify", str(path), "--plot", str(tmp_path / "fit.png")]) == 0
    out = capsys.readouterr().out
    tau_ms = float(out.split("tau = ")[1].split(" ms")[0])
    assert abs(tau_ms - 45.0) < 1.5 and (tmp_path / "fit.png").stat().st_size > 10_000
    assert main(["identify", str(path), "--json", "--no-dead-time"]) == 0
    assert '"tau": 0.04' in capsys.readouterr().out


def test_cli_identify_reports_missing_columns(tmp_path, capsys):
    path = tmp_path / "other.csv"
    _write(path, *step_record(0.03), names=("time", "u_s", "ds"))
    assert main(["identify", str(path)]) == 2
    assert "missing column(s) t, command, velocity" in capsys.readouterr().err
    assert main(["identify", str(path), "--t-column", "time", "--command-column", "u_s",
                 "--velocity-column", "ds"]) == 0


def test_identified_time_constants_are_written_as_node_parameters(tmp_path, capsys):
    """Issue 11: ``--params-out FILE`` writes the fitted tau as crane.tau_s / crane.tau_l (by --joint) of a node
    parameters file, merged into FILE if it exists, so the nodes (a second --params-file) and the offline tools
    (crane-sc simulate --crane FILE) run with the identified drives."""
    from crane_sc.cranes import load_crane
    import yaml

    trolley, hoist, out = tmp_path / "trolley.csv", tmp_path / "hoist.csv", tmp_path / "drives.yaml"
    _write(trolley, *step_record(0.045, 2))
    _write(hoist, *step_record(0.06, 3, axis=1), names=("t", "command", "velocity"))
    assert main(["identify", str(trolley), "--params-out", str(out)]) == 0
    assert main(["identify", str(hoist), "--joint", "hoist", "--params-out", str(out)]) == 0
    assert "wrote crane.tau_l" in capsys.readouterr().out
    crane = yaml.safe_load(out.read_text())["/**"]["ros__parameters"]["crane"]
    assert crane["tau_s"] == pytest.approx(0.045, rel=0.05) and crane["tau_l"] == pytest.approx(0.06, rel=0.05)
    assert load_crane(str(out)).params.tau_l == crane["tau_l"]
    out.write_text("not: [a, params file")
    assert main(["identify", str(trolley), "--params-out", str(out)]) == 2
    assert "--params-out" in capsys.readouterr().err
