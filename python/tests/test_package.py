"""The package as a whole: every public callable has a docstring, and badet/_core.pyi lists every
name of the extension with the parameter names of its bindings."""

import ast
import inspect
import pathlib
import re

import pytest

import badet
import badet._core as core

PACKAGE_DIR = pathlib.Path(badet.__file__).parent
SUBMODULES = ["batch", "evaluation", "features", "oba", "pipeline", "ransac", "sim", "solver", "tracking"]


def binding_doc(obj):
    """The docstring of a callable without pybind11's signature line (empty when there is none)."""
    doc = inspect.getdoc(obj) or ""
    if isinstance(obj, type) or not doc:
        return doc.strip()
    name = getattr(obj, "__name__", "")
    lines = doc.splitlines()
    if lines and (lines[0].startswith(name + "(") or lines[0].startswith("(")):
        lines = lines[1:]
    return "\n".join(lines).strip()


def public_callables():
    """(qualified name, object) for every public function, class, method and property."""
    seen = []
    modules = [("badet", badet)] + [(f"badet.{m}", getattr(badet, m)) for m in SUBMODULES]
    for mod_name, mod in modules:
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.ismodule(obj):
                continue
            seen.append((f"{mod_name}.{name}", obj))
            if isinstance(obj, type):
                for attr, member in vars(obj).items():
                    if attr.startswith("_") and attr != "__init__":
                        continue
                    if isinstance(member, property):
                        seen.append((f"{mod_name}.{name}.{attr}", member))  # pybind11 keeps the doc here
                    elif isinstance(member, (staticmethod, classmethod)):
                        seen.append((f"{mod_name}.{name}.{attr}", getattr(obj, attr)))
                    elif callable(member):
                        seen.append((f"{mod_name}.{name}.{attr}", member))
    return seen


def test_modules_have_docstrings():
    for m in ["badet"] + [f"badet.{s}" for s in SUBMODULES]:
        mod = badet if m == "badet" else getattr(badet, m.split(".")[1])
        assert (mod.__doc__ or "").strip(), f"{m} has no module docstring"


def test_every_public_callable_has_a_docstring():
    items = public_callables()
    assert len(items) > 60  # the walk found the package
    missing = [name for name, obj in items if len(binding_doc(obj)) < 5]
    assert not missing, f"no docstring: {missing}"


def stub_names(path):
    """Top-level names a stub defines or re-exports, and its functions' parameter names."""
    tree = ast.parse(path.read_text())
    names, params = set(), {}

    def params_of(fn):
        a = fn.args
        out = [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs]
        return [p for p in out if p != "self"]

    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
            if isinstance(node, ast.FunctionDef):
                params[node.name] = params_of(node)
            else:
                for item in node.body:
                    if isinstance(item, ast.FunctionDef):
                        params[f"{node.name}.{item.name}"] = params_of(item)
        elif isinstance(node, ast.ImportFrom) and node.level == 1:
            for alias in node.names:
                names.add(alias.asname or alias.name)
    return names, params


def split_top_level(text):
    """Splits 'a: x[int, str] = 1, b: y' at commas outside brackets."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip():
        parts.append(cur)
    return [p.strip() for p in parts]


def binding_params(obj):
    """Parameter names from pybind11's signature line, e.g. 'f(a: object, *, b: int = 1, **kwargs)'."""
    first = (obj.__doc__ or "").splitlines()[0]
    m = re.match(r"^[\w.]*\((.*)\)\s*(->.*)?$", first)
    assert m, f"no signature line: {first!r}"
    names = []
    for p in split_top_level(m.group(1)):
        name = p.split(":")[0].split("=")[0].strip()
        if name in ("*", "/", "self", "") or name.startswith("**"):
            continue
        names.append(name)
    return names


def core_public_names(mod):
    return {n for n in dir(mod) if not n.startswith("_")}


def test_core_stub_lists_every_name():
    names, _ = stub_names(PACKAGE_DIR / "_core.pyi")
    missing = core_public_names(core) - names
    assert not missing, f"_core.pyi lacks {sorted(missing)}"
    extra = names - core_public_names(core) - {"ArrayLike", "BoxLike"}
    assert not extra, f"_core.pyi names what _core does not define: {sorted(extra)}"


@pytest.mark.parametrize("sub", ["batch", "features", "oba", "ransac", "solver"])
def test_submodule_stubs_list_every_name(sub):
    names, _ = stub_names(PACKAGE_DIR / f"{sub}.pyi")
    missing = core_public_names(getattr(core, sub)) - names
    assert not missing, f"{sub}.pyi lacks {sorted(missing)}"


def stub_for(qualified):
    """The stub file and name that type `qualified` (a name in badet._core)."""
    parts = qualified.split(".")
    if parts[0] in SUBMODULES and len(parts) > 1:
        return PACKAGE_DIR / f"{parts[0]}.pyi", ".".join(parts[1:])
    for sub in ("evaluation", "pipeline", "sim", "tracking"):
        names, _ = stub_names(PACKAGE_DIR / f"{sub}.pyi")
        if parts[0] in names:
            return PACKAGE_DIR / f"{sub}.pyi", qualified
    return PACKAGE_DIR / "_core.pyi", qualified


def core_functions():
    out = []
    for name in sorted(core_public_names(core)):
        obj = getattr(core, name)
        if inspect.ismodule(obj):
            out += [(f"{name}.{n}", getattr(obj, n)) for n in sorted(core_public_names(obj))]
        elif isinstance(obj, type):
            for attr, member in vars(obj).items():
                if (not attr.startswith("_") or attr == "__init__") and callable(member) and not isinstance(member, type):
                    out.append((f"{name}.{attr}", getattr(obj, attr)))
        else:
            out.append((name, obj))
    return out


@pytest.mark.parametrize("qualified,obj", core_functions(), ids=lambda v: v if isinstance(v, str) else "")
def test_stub_parameters_match_the_bindings(qualified, obj):
    path, name = stub_for(qualified)
    _, params = stub_names(path)
    assert name in params, f"{path.name} has no signature for {name}"
    assert params[name] == binding_params(obj), f"{path.name}: {name}"
