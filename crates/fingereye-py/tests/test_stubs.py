"""The type stubs shipped in the wheel name exactly the extension's classes, methods and properties."""

import ast
import pathlib

import fingereye._native as native

STUBS = pathlib.Path(__file__).resolve().parents[1] / "python" / "fingereye" / "_native.pyi"


def stub_names():
    tree = ast.parse(STUBS.read_text())
    top, members = set(), {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            top.add(node.name)
            members[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef)}
        elif isinstance(node, ast.FunctionDef):
            top.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            top.add(node.target.id)
    return top, members


def public(obj):
    return {n for n in dir(obj) if not n.startswith("_")} | ({"__init__", "__len__"} & set(vars(obj)))


def test_stubs_match_the_extension():
    top, members = stub_names()
    exported = {n for n in dir(native) if not n.startswith("_")} | {"__version__"}
    assert top == exported
    for name, names in members.items():
        cls = getattr(native, name)
        if name == "FingerEyeError":
            continue
        # __init__ is the stub's spelling of the Rust constructor (#[new]).
        want = public(cls) | ({"__init__"} if "__init__" in names else set())
        assert names == want, name
