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


def _loaded_after(statement: str, modules: list[str]) -> list[str]:
    code = f"import sys\n{statement}\nprint(' '.join(m for m in {modules!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_import_and_cli_help_load_nothing_heavy():
    # PERF.md target 8: `arf --help` within 0.1 s
    heavy = ["numpy", "scipy", "pydantic", "rich", "httpx", "cryptography", "arfsec.model"]
    assert _loaded_after("import arfsec, arfsec.cli", heavy) == []


def test_verification_needs_neither_the_document_model_nor_numpy():
    # a smaller trusted base for `arf verify`, and its start-up time (docs/security-model.md)
    heavy = ["numpy", "scipy", "pydantic", "arfsec.model", "arfsec.security.authfeatures",
             "arfsec.security.package_protect", "arfsec.security.package_unprotect",
             "arfsec.security.protected_read", "arfsec.security.protect_select"]
    assert _loaded_after("from arfsec.security import check_package, verify_package", heavy) == []


def test_security_all_lists_exactly_its_lazy_exports():
    import arfsec.security as security

    assert set(security.__all__) == set(security._EXPORTS)
    for name in security.__all__:
        assert getattr(security, name) is not None


def test_all_lists_exactly_the_lazy_exports():
    assert set(arfsec.__all__) - {"__version__"} == set(arfsec._EXPORTS)
