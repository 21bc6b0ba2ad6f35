import subprocess
import sys

import arfsec


def test_public_names_resolve_and_nothing_else_leaks():
    for name in arfsec.__all__:
        assert getattr(arfsec, name) is not None
    assert "Avatar" in dir(arfsec)
    try:
        arfsec.does_not_exist  # noqa: B018
    except AttributeError as e:
        assert "does_not_exist" in str(e)
    else:
        raise AssertionError("unknown attribute resolved")


def test_import_and_cli_help_do_not_load_numpy():
    code = "import sys, arfsec, arfsec.cli; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_all_lists_exactly_the_lazy_exports():
    assert set(arfsec.__all__) - {"__version__"} == set(arfsec._EXPORTS)
