"""`models/` takes arrays: it imports neither MuJoCo, dm_control, `sim` nor `scenes` (rendering
lives in `sim.training_views` and `sim.recorder`)."""
import ast
import pathlib
import subprocess
import sys

MODELS = pathlib.Path(__file__).resolve().parents[2] / "models"
FORBIDDEN = {"mujoco", "dm_control", "sim", "scenes"}


def test_models_sources_import_no_simulator() -> None:
    offenders = []
    sources = sorted(MODELS.rglob("*.py"))
    assert len(sources) >= 5  # features, vgg, train_features, feature_eval, training_views, ...
    for py in sources:
        for node in ast.walk(ast.parse(py.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) in (
                    "import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant):
                names = [str(node.args[0].value)]
            offenders += [f"{py.relative_to(MODELS)}:{node.lineno}: {n}" for n in names
                          if n.split(".")[0] in FORBIDDEN]
    assert offenders == []


def test_importing_the_models_loads_no_simulator() -> None:
    code = ("import sys, models.features, models.train_features, models.feature_eval, models.training_views; "
            f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({sorted(FORBIDDEN)!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
