"""The package as a user installs it: extras that pin what requirements.txt pins, and a wheel that works
in an empty environment with no extras, and with some."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _name(req: str) -> str:
    return re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.-]+", req).group(0)).lower()


def _pins(lines) -> dict[str, str]:
    out = {}
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"{line!r} is not pinned with =="
            out[_name(name)] = version.strip()
    return out


def _project():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _extras() -> dict[str, dict[str, str]]:
    extras = _project()["optional-dependencies"]
    return {k: _pins(v) for k, v in extras.items() if k != "all"}


def test_requirements_txt_is_the_lock_of_the_core_all_and_test():
    """One source of truth: requirements.txt pins exactly the core dependencies, every extra and the
    test set, each at the version pyproject.toml pins."""
    locked = _pins((ROOT / "requirements.txt").read_text().splitlines())
    declared = dict(_pins(_project()["dependencies"]))
    for name, pins in _extras().items():
        for pkg, version in pins.items():
            assert declared.setdefault(pkg, version) == version, f"[{name}] pins {pkg}=={version}, elsewhere {declared[pkg]}"
    assert declared == locked


def test_all_is_every_extra_but_the_tests():
    (all_,) = _project()["optional-dependencies"]["all"]
    named = set(re.search(r"\[(.*)\]", all_).group(1).split(","))
    assert _name(all_) == "snn-compile" and named == set(_extras()) - {"test"}


def test_a_fresh_install_works_with_no_extras_and_with_some():
    """tools/fresh_venv.py: the wheel's contents, the core install (summary, reference target, one-line
    errors naming a missing extra), then [torch,nir] (torch target, NIR out and in)."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, str(ROOT / "tools" / "fresh_venv.py")], capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0 and "a fresh install works" in done.stdout, done.stdout + done.stderr


def test_every_module_the_cli_names_comes_with_the_extra_it_names():
    """snn_compile.extras tells a user which extra brings a missing module: that extra of pyproject.toml
    must install the distribution whose files hold the module (as the installed distributions record)."""
    import importlib.util
    from importlib.metadata import distributions

    from snn_compile.extras import EXTRA_OF_MODULE

    extras = _extras()
    named = {pkg for pins in extras.values() for pkg in pins}
    owner = {}  # installed file -> distribution, for the distributions the extras name
    for dist in distributions():
        if _name(dist.metadata["Name"]) in named:
            for f in dist.files or ():
                owner.setdefault(str(dist.locate_file(f)), _name(dist.metadata["Name"]))
    for module, extra in EXTRA_OF_MODULE.items():
        origin = importlib.util.find_spec(module).origin
        assert owner.get(origin) in extras[extra], (module, extra, owner.get(origin))


def test_version_and_provenance(capsys):
    """--version prints pyproject.toml's version and the source fingerprint; the SpiNNaker deployment's
    script and README carry the same line."""
    import pytest

    from backends import compile
    from snn_compile.cli import main
    from snn_graph import LIF, Graph, OneToOne, Population, Projection, SpikeSource
    from snn_graph.cache import source_fingerprint

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    line = f"snn-compile {_project()['version']} (source fingerprint {source_fingerprint()})"
    assert e.value.code == 0 and capsys.readouterr().out.strip() == line
    g = Graph({"s": Population("s", (2,), SpikeSource()), "n": Population("n", (2,), LIF())},
              [Projection("s", "n", OneToOne(), "excitatory", 1.0, 1.0)], 1.0, "tiny")
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        script = compile(g, "spinnaker").write(d)
        assert line in script.read_text() and line in (Path(d) / "README.md").read_text()


def test_the_demo_summary_sets_the_demo_beside_the_full_runs(tmp_path, capsys):
    """tools/demo_summary.py: this demo's hit rates (from each loop's metrics) beside the snapshot's full
    runs and the paper's figure, as the snapshot's own CSV gives them."""
    import csv
    import json
    import subprocess
    import sys

    rows = {r["who"]: r for r in csv.DictReader((ROOT / "docs/reproduction/binary_gate/binary_gate_vs_humans.csv").open())}
    like = rows["nPA (ours, torch, upstream table, paper network, 10 run(s), 1000 episodes)"]
    best = rows["nPA (ours, torch, upstream table, lowlatency network, tracked loop, 10 run(s), 1000 episodes)"]
    paper = rows["nPA (paper, SpiNNaker)"]
    for name, hits, actions in (("paper", 3, 8), ("best", 6, 8)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "loop_metrics.json").write_text(json.dumps(
            {"hit_rate": hits / actions, "hits": hits, "actions": actions, "episodes": 5}))
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "demo_summary.py"), str(tmp_path / "paper"),
                           str(tmp_path / "best")], capture_output=True, text=True, check=True)
    lines = done.stdout.splitlines()
    assert "like for like" in lines[2] and "37.5 % (3/8, 5 balls)" in lines[2]
    assert f"{float(like['hit_rate_pct']):.1f} %" in lines[2] and f"{float(paper['hit_rate_pct']):.1f} %" in lines[2]
    assert "project's best" in lines[3] and "75.0 % (6/8, 5 balls)" in lines[3]
    assert f"{float(best['hit_rate_pct']):.1f} %" in lines[3]
    assert (tmp_path / "summary.md").is_file()
