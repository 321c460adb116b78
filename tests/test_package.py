import subprocess
import sys


def test_import_is_light():
    """`import wbqp` loads neither Pinocchio, ProxSuite, PyBullet nor Meshcat."""
    code = (
        "import sys, wbqp; heavy = [m for m in ('pinocchio', 'proxsuite', 'pybullet', "
        "'meshcat', 'matplotlib') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_public_api_names_resolve():
    import wbqp

    for name in (
        "Robot",
        "Controller",
        "TaskStack",
        "load_scenario",
        "simulate",
        "Record",
        "plot_paper_figures",
    ):
        assert callable(getattr(wbqp, name))
    assert wbqp.plants.KinematicPlant is not None
    assert wbqp.hierarchy.HierarchySolver is not None
