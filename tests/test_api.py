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
