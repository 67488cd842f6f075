"""validation/reach_rule.py: the stored ladders replayed with the out-of-reach rule, an
end called wrong where a later level could still have converged."""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

_dir = Path(__file__).resolve().parents[1] / "validation"
_spec = importlib.util.spec_from_file_location("reach_rule", _dir / "reach_rule.py")
RR = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(RR)


def _ladder(nws, N0=1000, converged=False):
    lv = [{"grains": N0 * 2 ** i, "grains_per_wave": nw} for i, nw in enumerate(nws)]
    return {"levels": lv, "converged": converged, "N": lv[-1]["grains"]}


def test_an_end_is_wrong_where_a_later_level_could_still_have_converged():
    sites = {(0.95, 0.95): _ladder([5e4, 4.5e4, 4e4, 3.8e4]),  # stays above: right
             (0.2, 0.5): _ladder([600.0, 3.5e5, 401.0, 370.0], converged=True),
             (0.3, 0.3): _ladder([math.inf, math.inf, math.inf])}  # no waves: not judged
    one = RR.replay(sites, 1, 16000)
    assert [(e["mu"], e["N"], e["wrong"]) for e in one] == [(0.2, 2000, True),
                                                            (0.95, 2000, False)]
    assert one[0]["later_below"] == [4000, 8000] and one[0]["converged_later"]
    three = RR.replay(sites, 3, 16000)
    assert [(e["mu"], e["N"]) for e in three] == [(0.95, 4000)]
    assert three[0]["later_levels"] == [8000] and not three[0]["wrong"]


def test_the_script_reads_a_store_and_refuses_a_missing_one(tmp_path):
    pts = [{"mu": 0.95, "nu": 0.95, "N": 8000, "converged": False,
            "levels": [{"N": 1000 * 2 ** i, "grains_per_wave": nw}
                       for i, nw in enumerate([5e4, 4.5e4, 4e4, 3.8e4])]}]
    (tmp_path / "atlas.json").write_text(json.dumps({"plane": pts, "cuts": []}))
    out = tmp_path / "rr" / "reach_rule"
    run = subprocess.run([sys.executable, str(_dir / "reach_rule.py"), "--store",
                          str(tmp_path), "--out", str(out), "--levels", "3",
                          "--n-max", "16000"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "3 level(s) in a row: ends 1 ladder(s), 0 wrongly: (0.95, 0.95) at N = 4000" \
        in run.stdout
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["runs"][0]["ends"][0]["N"] == 4000 and out.with_suffix(".png").stat().st_size
    bad = subprocess.run([sys.executable, str(_dir / "reach_rule.py"), "--store",
                          str(tmp_path / "none")], capture_output=True, text=True)
    assert bad.returncode == 2 and "no atlas.json there" in bad.stderr
    assert "Traceback" not in bad.stderr
    bad = subprocess.run([sys.executable, str(_dir / "reach_rule.py"), "--levels", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "'0': give positive whole numbers" in bad.stderr
