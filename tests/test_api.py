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


SUBPACKAGES = ("idmpc.models", "idmpc.identification", "idmpc.signals", "idmpc.control", "idmpc.application",
               "idmpc.design", "idmpc.validation", "idmpc.sim", "idmpc.nmpc", "idmpc.plants", "idmpc.qp",
               "idmpc.scenario", "idmpc.studies")


def _api_callables():
    """Every callable of the public API (idmpc and each sub-package's ``__all__``), once,
    with the public methods of its classes (those defined in idmpc)."""
    import enum
    import importlib
    import inspect

    seen, out = set(), []
    for package in ("idmpc", *SUBPACKAGES):
        mod = importlib.import_module(package)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if (not callable(obj) or id(obj) in seen or not getattr(obj, "__module__", "").startswith("idmpc")
                    or (inspect.isclass(obj) and issubclass(obj, BaseException | enum.Enum))):
                continue
            seen.add(id(obj))
            out.append((f"{package}.{name}", obj))
            if not inspect.isclass(obj):
                continue
            for attr, member in vars(obj).items():
                func = member.__func__ if isinstance(member, classmethod | staticmethod) else member
                if not attr.startswith("_") and inspect.isfunction(func):
                    out.append((f"{package}.{name}.{attr}", func))
    return out


def test_every_public_callable_has_numpydoc_sections():
    """numpydoc on the whole public API: a function or method names each of its
    arguments under Parameters and has a Returns section unless it returns None (or never
    returns); a class names its constructor's arguments under Parameters or Attributes."""
    import inspect

    missing = []
    for name, obj in _api_callables():
        try:
            sig = inspect.signature(obj)
        except (TypeError, ValueError):
            continue
        params = [p for p in sig.parameters if not p.startswith("_") and p not in ("self", "cls")]
        doc = inspect.getdoc(obj) or ""
        sections = ("Parameters\n", "Attributes\n") if inspect.isclass(obj) else ("Parameters\n",)
        if params and not any(s in doc for s in sections):
            missing.append(f"{name}: no Parameters section")
        elif params:
            absent = [p for p in params if p not in doc]
            if absent:
                missing.append(f"{name}: {absent} not described")
        if (not inspect.isclass(obj) and sig.return_annotation not in (None, "None", "NoReturn")
                and "Returns\n" not in doc and "Yields\n" not in doc):
            missing.append(f"{name}: no Returns section")
    assert not missing, missing
