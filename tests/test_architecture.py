"""The layering rules of docs/architecture.md, checked on every module's imports.

Each module belongs to a layer; an import may point to its own layer's package or to a
lower layer, never up, and sibling packages of one layer (``nn`` and ``planning``; the
env families) stay independent. Imports inside functions and under ``TYPE_CHECKING``
count too. The package tops (``acstate_wrapper``, ``exo_envs``) only re-export lazily.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# (prefix, layer, unit): the longest matching prefix wins; units of one layer are siblings
LAYERS: list[tuple[str, int, str]] = [
    ("exo_envs.validation", 0, "exo_envs.validation"),
    ("exo_envs.grid", 0, "exo_envs.grid"),
    ("exo_envs.lazy", 0, "exo_envs.lazy"),
    ("exo_envs.viewer", 0, "exo_envs.viewer"),
    ("exo_envs.core", 1, "exo_envs.core"),
    ("exo_envs", 2, "exo_envs.<family>"),  # maze/, arm/, house/, noise/, ...: one unit each
    ("exo_envs.stock", 3, "exo_envs.stock"),  # stock envs made Ex-BMDPs with noise/
    ("exo_envs.suite", 4, "exo_envs.suite"),
    ("exo_envs.play", 6, "exo_envs.play"),  # tools that make registered envs
    ("exo_envs.noise.gallery", 6, "exo_envs.noise.gallery"),
    ("acstate_wrapper.data", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.minari_io", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.run_folder", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.exact_losses", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.markov_check", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.code_consistency", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.metrics", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.ground_truth", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.config_json", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.host_allocator", 10, "acstate_wrapper.foundation"),
    ("acstate_wrapper.nn", 11, "acstate_wrapper.nn"),
    ("acstate_wrapper.planning", 11, "acstate_wrapper.planning"),
    ("acstate_wrapper.training", 12, "acstate_wrapper.training"),
    ("acstate_wrapper.checkpoint", 12, "acstate_wrapper.checkpoint"),
    ("acstate_wrapper.integrations", 13, "acstate_wrapper.integrations"),
    ("acstate_wrapper.jobs", 14, "acstate_wrapper.jobs"),
    ("acstate_wrapper.cli", 15, "acstate_wrapper.cli"),
]
TOPS = {"exo_envs": 5, "acstate_wrapper": 16}
"""The package ``__init__`` modules sit above everything they re-export."""
ENVS_FROM = 14
"""The lowest acstate_wrapper layer that may make environments (``exo_envs`` beyond its
dependency-free ``validation``): jobs and the CLI."""


def layer_of(module: str) -> tuple[int, str]:
    if module in TOPS:
        return TOPS[module], module
    best = max(
        (entry for entry in LAYERS if module == entry[0] or module.startswith(entry[0] + ".")),
        key=lambda entry: len(entry[0]),
        default=None,
    )
    if best is None:
        raise KeyError(module)
    _, layer, unit = best
    if unit == "exo_envs.<family>":
        unit = ".".join(module.split(".")[:2])
    return layer, unit


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path, module: str) -> list[tuple[int, str]]:
    """``(line, module)`` of every project import in ``path`` (absolute or relative)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            if node.module == "acstate_wrapper" and [a.name for a in node.names] == ["__version__"]:
                continue  # the version string, which the package top defines
            found += [(node.lineno, base)]
    return [(line, name) for line, name in found if name.split(".")[0] in TOPS]


def sources() -> list[Path]:
    return sorted(
        path
        for package in TOPS
        for path in (ROOT / package).rglob("*.py")
        if "__pycache__" not in path.parts
    )


def violations(path: Path) -> list[str]:
    module = module_name(path)
    layer, unit = layer_of(module)
    found = []
    for line, target in imported_modules(path, module):
        if module in TOPS and target.startswith(module):
            continue  # a package top re-exports what is below it
        target_layer, target_unit = layer_of(target)
        where = f"{path.relative_to(ROOT)}:{line}: {module} (layer {layer}) imports {target}"
        if module.startswith("exo_envs") and target.startswith("acstate_wrapper"):
            found.append(f"{where}: the environments never depend on the learner")
        elif target_layer > layer:
            found.append(f"{where} (layer {target_layer}): imports point down")
        elif target_layer == layer and target_unit != unit:
            found.append(f"{where}: sibling packages of one layer stay independent")
        elif (
            module.startswith("acstate_wrapper")
            and target.startswith("exo_envs")
            and target != "exo_envs.validation"
            and layer < ENVS_FROM
        ):
            found.append(f"{where}: only jobs and the CLI make environments")
    return found


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down(path):
    assert violations(path) == []


def test_the_rule_catches_an_upward_import(tmp_path, monkeypatch):
    bad = ROOT / "acstate_wrapper" / "nn" / "encoders.py"
    fake = tmp_path / "acstate_wrapper" / "nn" / "encoders.py"
    fake.parent.mkdir(parents=True)
    fake.write_text(bad.read_text() + "\nfrom acstate_wrapper.jobs.discover import discover\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    found = violations(fake)
    assert len(found) == 1 and "imports point down" in found[0]


def test_every_module_has_a_layer():
    for path in sources():
        layer_of(module_name(path))


def test_public_api_at_the_top_without_torch():
    code = (
        "import sys, acstate_wrapper, exo_envs\n"
        "assert 'torch' not in sys.modules and 'cv2' not in sys.modules, 'eager import'\n"
        "from acstate_wrapper import (ACStateObservation, VecACStateObservation,\n"
        "    ACStateFeaturesExtractor, TrainConfig, train, Trajectory, collect_random,\n"
        "    explore, ExploreConfig, load_model, save_model, TabularPlannerAgent)\n"
        "from exo_envs import NineMazeEnv, ResetMazeEnv, DistractorArmEnv, HouseNavEnv\n"
        "assert set(acstate_wrapper.__all__) <= set(dir(acstate_wrapper))\n"
        "print(TrainConfig().objective, NineMazeEnv.__name__)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["acstate", "NineMazeEnv"]


def test_unknown_attribute_is_an_attribute_error():
    import acstate_wrapper
    import exo_envs

    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        acstate_wrapper.Nope  # noqa: B018
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        exo_envs.Nope  # noqa: B018
