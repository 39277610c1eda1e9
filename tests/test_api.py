"""The public API is documented (a python-control habit): every exported name has a docstring."""

import inspect

import idmpc


def test_every_public_name_is_documented():
    missing = []
    for name in idmpc.__all__:
        obj = getattr(idmpc, name)
        if name.startswith("__") or not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if not (obj.__doc__ or "").strip():
            missing.append(name)
    assert not missing, f"undocumented public names: {missing}"


def test_no_heavy_optional_imports_at_import_time():
    import subprocess
    import sys

    code = "import idmpc, sys; print(sorted(m for m in ('cvxpy', 'joblib', 'osqp') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_public_functions_document_their_parameters():
    """numpydoc: every public callable of idmpc with two or more arguments has a Parameters
    (or, for a data class, Attributes) section that names each of them."""
    import inspect

    missing = []
    for name in idmpc.__all__:
        obj = getattr(idmpc, name)
        if (inspect.isclass(obj) and issubclass(obj, BaseException)) or not callable(obj):
            continue
        try:
            sig = inspect.signature(obj)
        except (TypeError, ValueError):
            continue
        params = [p for p in sig.parameters if not p.startswith("_") and p != "self"]
        doc = inspect.getdoc(obj) or ""
        if len(params) < 2:
            continue
        if "Parameters\n" not in doc and "Attributes\n" not in doc:
            missing.append(f"{name}: no Parameters section")
            continue
        undocumented = [p for p in params if p not in doc and p not in ("kwargs", "options", "overrides")]
        if undocumented:
            missing.append(f"{name}: {undocumented}")
    assert not missing, missing


def test_public_functions_say_what_they_return():
    """numpydoc: every public function of idmpc has a Returns section."""
    import inspect

    missing = [name for name in idmpc.__all__ if inspect.isfunction(getattr(idmpc, name))
               and "Returns\n" not in (inspect.getdoc(getattr(idmpc, name)) or "")]
    assert not missing, missing


SUBPACKAGES = ("idmpc.models", "idmpc.identification", "idmpc.signals", "idmpc.control", "idmpc.application",
               "idmpc.design", "idmpc.validation", "idmpc.sim", "idmpc.nmpc", "idmpc.plants", "idmpc.qp",
               "idmpc.scenario", "idmpc.studies")


def test_subpackage_functions_are_documented():
    """numpydoc: every function each sub-package exports (its ``__all__``) has a Parameters
    section naming its arguments (two or more) and a Returns section (unless it returns None)."""
    import importlib
    import inspect

    missing = []
    for package in SUBPACKAGES:
        mod = importlib.import_module(package)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if not inspect.isfunction(obj):
                continue
            sig = inspect.signature(obj)
            params = [p for p in sig.parameters if not p.startswith("_") and p not in ("kwargs", "kw")]
            doc = inspect.getdoc(obj) or ""
            if len(params) >= 2 and ("Parameters\n" not in doc or any(p not in doc for p in params)):
                missing.append(f"{package}.{name}: Parameters")
            if "Returns\n" not in doc and sig.return_annotation not in (None, "None"):
                missing.append(f"{package}.{name}: Returns")
    assert not missing, missing
