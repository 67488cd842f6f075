"""The closed pipe (a floor instead of the periodic wrap): the bouncing ball's geometric
series, event-by-event agreement with the pure-Python reference, a column that comes to
rest (TC model, restitution laws, the exact model), checkpoints and bad input."""

import json
import math

import numpy as np
import pytest

from grainpipe import ClosedPipe, CollapseError, ParameterError, Params, Simulation
from grainpipe.cli import main
from grainpipe.sedimentation import Sedimentation
from lockstep import lockstep_closed


def _ball(floor, h=1.0, g=1.0, **kw):
    """Grain 0 dropped from rest at height ``h``; grain 1 far above (it arrives long after
    grain 0's bounces are over)."""
    return Params(N=2, mu=0.5, nu=0.9, L=4000.0, g=g, floor=floor, positions=[h, 3000.0],
                  velocities="constant:0", **kw)


def test_bouncing_ball_is_the_geometric_series():
    e, h, g = 0.8, 1.0, 1.0
    pipe = ClosedPipe(_ball(e, h, g), rest_height=1e-9)
    # it comes to rest at the first bounce that would rise less than the rest height
    h_rest = pipe.rest_height / pipe.params.rho
    n_rest = math.ceil(math.log(h_rest / h) / (2 * math.log(e)))
    assert n_rest == 30
    log = pipe.record_events(n_rest)
    assert np.all(log.pair == -1)  # every event a bounce of grain 0 on the floor
    v1 = math.sqrt(2 * g * h)
    k = np.arange(n_rest)
    # t_n = t_1 + sum_{j < n} 2 e^j v1 / g (the n-th impact), speeds e^n v1
    expected_t = math.sqrt(2 * h / g) + 2 * v1 / g * e * (1 - e**k) / (1 - e)
    np.testing.assert_allclose(log.time, expected_t, rtol=1e-12)
    np.testing.assert_allclose(-log.v_upper, v1 * e**k, rtol=1e-12)
    np.testing.assert_allclose(log.v_lower, e * -log.v_upper, rtol=1e-15)
    assert pipe.n_rest == 1 and pipe.bounces == n_rest
    assert pipe.positions[0] == 0.0 and pipe.velocities[0] == 0.0


@pytest.mark.parametrize("case", [
    {},
    {"masses": "uniform:0.5,2", "mu_law": "mcnamara:0.5,0.05", "mu": None,
     "floor": "mcnamara:0.8,0.05", "d": 0.005, "tc_rule": "mu"},
    {"t_c": 0.0},
    {"drag": "1.0,0.5"},  # linear drag, air pushed up (terminal velocity still downwards)
])
def test_closed_pipe_agrees_with_the_reference(case):
    kw = {"N": 12, "mu": 0.5, "nu": 0.9, "rho": 100.0, "floor": 0.8, "positions": "random",
          "seed": 3, "t_c": 1e-4, **case}
    pipe, n, kinds = lockstep_closed(Params(**kw), 600)
    assert kinds["pair"] > 50 and kinds["bounce"] > 50 and kinds["rest"] >= 1
    assert n == pipe.events == kinds["pair"] + kinds["bounce"]


@pytest.mark.parametrize("physics", [
    {"floor": 0.8},
    {"floor": "viscoelastic:0.8,0.01", "mu_law": "mcnamara:0.5,0.01", "mu": None},
    {"floor": 0.8, "t_c": 0.0, "N": 40},
])
def test_a_column_comes_to_rest(physics):
    kw = {"N": 150, "mu": 0.5, "nu": 0.9, "rho": 100.0, **physics}
    s = Sedimentation(t_max=2000.0, sample_dt=5.0).compute(Params(**kw))
    assert s.settled and s.n_rest == kw["N"]
    assert 0 < s.settle_time < 2000.0
    pipe = s.pipe
    assert pipe.kinetic_energy == 0.0 and np.all(pipe.positions == 0.0)
    energy = s.samples["kinetic"] + s.samples["potential"]
    # energy never grows (the TC model's elastic collisions keep it)
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    assert np.all(np.diff(s.samples["n_rest"]) >= 0)
    # a settled column has no events left and waits: run and advance reach their time
    events, later = pipe.events, pipe.time + 50.0
    assert pipe.run(later).time == later and pipe.advance(25.0).time == later + 25.0
    assert pipe.events == events


def test_bounces_under_drag_agree_with_a_root_finder():
    from decimal import Decimal, getcontext

    p = _ball(0.8, drag="0.02")  # gamma 0.02 sqrt(rho g): 4.5e-4 per time unit here
    pipe = ClosedPipe(p, rest_height=1e-12)
    log = pipe.record_events(12)
    assert np.all(log.pair == -1)
    # the same series by Newton's method in 50-digit arithmetic on the closed form
    # x(s) = x0 + c s + (v0 - c)(1 - exp(-k s)) / k, c = -g / k
    getcontext().prec = 50
    k, g = Decimal(p.gamma_abs), Decimal(p.g)
    c = -g / k
    x0, v0, t, times = Decimal(1), Decimal(0), Decimal(0), []
    for _ in range(12):
        s = Decimal(2) * max(v0, Decimal(0)) / g + Decimal("1e-3")
        for _ in range(100):
            decay = (-k * s).exp()
            s -= (x0 + c * s + (v0 - c) * (1 - decay) / k) / (c + (v0 - c) * decay)
        t += s
        times.append(float(t))
        x0, v0 = Decimal(0), Decimal("-0.8") * (c + (v0 - c) * (-k * s).exp())
    np.testing.assert_allclose(log.time, times, rtol=1e-13)
    # drag delays the first impact and makes every impact slower than in free fall
    free = ClosedPipe(_ball(0.8), rest_height=1e-12).record_events(12)
    assert log.time[0] > free.time[0] and np.all(-log.v_upper < -free.v_upper)


def test_air_faster_than_the_terminal_velocity_lifts_every_grain():
    # terminal velocity u - g / gamma > 0: nothing ever reaches the floor
    p = Params(N=20, mu=0.5, nu=0.9, rho=100.0, floor=0.8, drag="2.0,3.0")
    pipe = ClosedPipe(p).run(200.0)
    assert pipe.bounces == 0 and pipe.n_rest == 0
    terminal = p.u_abs - p.g / p.gamma_abs
    np.testing.assert_allclose(pipe.velocities, terminal, rtol=1e-6)


def test_the_exact_model_collapses_in_the_air_not_on_the_floor():
    # t_c = 0: a grain on the floor still comes to rest (the rest height), but the flying
    # grains' inelastic collapse is caught as in the periodic pipe
    p = Params(N=1000, mu=0.5, nu=0.9, rho=100.0, floor=0.8, t_c=0.0)
    with pytest.raises(CollapseError):
        ClosedPipe(p).settle(1000.0)


def test_checkpoint_continues_bitwise(tmp_path):
    p = Params(N=60, mu=None, nu=0.9, rho=100.0, floor="mcnamara:0.8,0.01", masses="uniform:0.5,2",
               mu_law="mcnamara:0.5,0.05")  # (the compiled variant of a lock-step case)
    a = ClosedPipe(p, rest_height=1e-5)
    a.run(40.0)
    a.save(tmp_path / "c.npz")
    b = ClosedPipe.load(tmp_path / "c.npz")
    assert b.rest_height == 1e-5 and b.params == p and b.n_rest == a.n_rest
    la, lb = a.record_events(3000), b.record_events(3000)
    for name in ("time", "pair", "v_upper", "v_lower"):
        assert np.array_equal(getattr(la, name), getattr(lb, name))
    Simulation(Params(N=10, mu=0.5, nu=0.9)).save(tmp_path / "p.npz")
    with pytest.raises(ParameterError, match="periodic"):
        ClosedPipe.load(tmp_path / "p.npz")


def test_params_round_trip_and_refusals():
    p = Params(N=10, mu=0.5, nu=0.9, floor="viscoelastic:0.7,0.1")
    assert Params.from_dict(json.loads(json.dumps(p.to_dict()))) == p
    assert Params(N=10, mu=0.5, nu=0.9).to_dict()["floor"] == "none"
    with pytest.raises(ParameterError, match="ClosedPipe"):
        Simulation(Params(N=10, mu=0.5, nu=0.9, floor=0.5))
    with pytest.raises(ParameterError, match="floor"):
        ClosedPipe(Params(N=10, mu=0.5, nu=0.9))
    with pytest.raises(ParameterError, match="no rule"):
        ClosedPipe(Params(N=10, mu=0.5, nu=0.9, floor=0.5, t_c=0), rest_height=0.0)


@pytest.mark.parametrize("argv, message", [
    (["--floor", "1.5"], "floor's restitution E must be in [0, 1], got 1.5"),
    (["--floor", "mcnamara:0.8,0"], "must be > 0"),
    (["--floor", "0.8", "--t-therm", "10"], "no meaning for the closed pipe"),
    (["--floor", "0.8", "--record", "x.nc"], "no meaning for the closed pipe"),
    (["--rest-height", "1e-3"], "closed pipe only"),
])
def test_cli_bad_floor_input_is_one_line(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--mu", "0.5", "--nu", "0.9", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_run_floor_json(capsys):
    assert main(["run", "--mu-law", "mcnamara:0.5,0.01", "--nu", "0.9", "--grains", "50",
                 "--density", "100", "--floor", "viscoelastic:0.8,0.01", "--t-run", "2000",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["closed"] and d["settled"] and d["n_rest"] == 50 and d["drag"] == "0"
    assert d["laws"]["floor"]["law"] == "viscoelastic" and d["laws"]["floor"]["E1"] == 0.8
    assert d["laws"]["mu"] == {"law": "mcnamara", "E0": 0.5, "V0": 0.01}
    assert d["events"] == d["collisions"] + d["bounces"]
    assert len(d["series"]["time"]) == len(d["series"]["n_rest"]) >= 1
