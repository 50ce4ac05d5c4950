"""The nodes read like ros2/examples (issue 15): every class in dexrl_ros/nodes/ sets its state in
``__init__``, declares no class attributes between its methods, and never switches on attribute
names with getattr/setattr/hasattr/delattr and a string literal.

Rules checked on the source (ast), per class of every dexrl_ros/nodes/*.py:

1. an attribute ``self.x`` assigned in any other method (or in a function nested in one, or in a
   closure defined in ``__init__``, which runs later) must be assigned in ``__init__`` of the class
   or of a base class defined in dexrl_ros/nodes;
2. each attribute ``__init__`` sets is set on every path through it: not only inside an ``if``
   branch, a loop or an ``except`` handler (an ``if`` counts when both branches set it);
3. no assignment in the class body after its first method;
4. no ``getattr``/``setattr``/``hasattr``/``delattr`` whose attribute name is a string literal.

The checker is tested on small examples below, so that it cannot pass by finding nothing.
"""

import ast
import textwrap
from pathlib import Path

import pytest

NODES_DIR = Path(__file__).resolve().parent.parent / "dexrl_ros" / "nodes"
NODE_FILES = sorted(NODES_DIR.glob("*.py"))
_SCOPES = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)


def _self_attrs(target):
    """Names X of ``self.X`` targets in an assignment target (tuples and starred included)."""
    if isinstance(target, ast.Attribute) and isinstance(target.value, ast.Name) and target.value.id == "self":
        return {target.attr}
    if isinstance(target, (ast.Tuple, ast.List)):
        return set().union(*(_self_attrs(t) for t in target.elts)) if target.elts else set()
    if isinstance(target, ast.Starred):
        return _self_attrs(target.value)
    return set()


def _stmt_targets(node):
    if isinstance(node, ast.Assign):
        return set().union(*(_self_attrs(t) for t in node.targets))
    if isinstance(node, (ast.AugAssign, ast.AnnAssign)):
        return _self_attrs(node.target)
    if isinstance(node, (ast.For, ast.AsyncFor)):
        return _self_attrs(node.target)
    if isinstance(node, (ast.With, ast.AsyncWith)):
        return set().union(*(_self_attrs(i.optional_vars) for i in node.items if i.optional_vars is not None)) \
            if node.items else set()
    return set()


def _walk_scope(node):
    """Nodes of this function's own scope: nested functions, lambdas and classes left out."""
    todo = list(ast.iter_child_nodes(node))
    while todo:
        n = todo.pop()
        if isinstance(n, _SCOPES):
            continue
        yield n
        todo.extend(ast.iter_child_nodes(n))


def _nested_scopes(node):
    """Functions and lambdas defined anywhere inside ``node`` (they run later, not now)."""
    todo = list(ast.iter_child_nodes(node))
    while todo:
        n = todo.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            yield n
        todo.extend(ast.iter_child_nodes(n))


def _assigned(func):
    """Attributes of self assigned in ``func``'s own scope."""
    out = set()
    for n in _walk_scope(func):
        out |= _stmt_targets(n)
    return out


def _always_assigned(stmts):
    """Attributes of self assigned on every path through ``stmts`` that completes normally."""
    out = set()
    for s in stmts:
        if isinstance(s, ast.If):
            out |= _always_assigned(s.body) & _always_assigned(s.orelse)
        elif isinstance(s, ast.Try):  # a handler that swallows the exception is rule 2's blind spot
            out |= _always_assigned(s.body) | _always_assigned(s.finalbody)
        elif isinstance(s, (ast.With, ast.AsyncWith)):
            out |= _stmt_targets(s) | _always_assigned(s.body)
        elif isinstance(s, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            out |= _stmt_targets(s)
    return out


def _base_names(cls):
    for b in cls.bases:
        if isinstance(b, ast.Name):
            yield b.id
        elif isinstance(b, ast.Attribute):
            yield b.attr  # common.DexrlNode -> DexrlNode


def problems(sources: dict) -> list:
    """Rule violations in ``sources`` ({file name: source text}), one text each."""
    trees = {name: ast.parse(src) for name, src in sources.items()}
    classes = {}  # class name -> (file, ClassDef)
    for name, tree in trees.items():
        for n in ast.walk(tree):
            if isinstance(n, ast.ClassDef):
                classes[n.name] = (name, n)

    def init_of(cls):
        return next((f for f in cls.body if isinstance(f, ast.FunctionDef) and f.name == "__init__"), None)

    def init_attrs(cls, seen=()):
        init = init_of(cls)
        attrs = _assigned(init) if init is not None else set()
        for b in _base_names(cls):
            if b in classes and b not in seen:
                attrs |= init_attrs(classes[b][1], seen + (cls.name,))
        return attrs

    out = []
    for cname, (fname, cls) in sorted(classes.items()):
        where = f"{fname}: class {cname}"
        init = init_of(cls)
        in_init = init_attrs(cls)
        later = {}  # attribute -> first method that assigns it outside __init__
        for f in cls.body:
            if not isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            scopes = list(_nested_scopes(f)) if f is init else [f, *_nested_scopes(f)]
            for sc in scopes:
                for a in sorted(_assigned(sc) if not isinstance(sc, ast.Lambda) else set()):
                    later.setdefault(a, f"{f.name}()" if sc is f else f"a function nested in {f.name}()")
        for a, meth in sorted(later.items()):
            if a not in in_init:
                out.append(f"{where}: self.{a} is first assigned in {meth}, not in __init__")
        if init is not None:
            always = _always_assigned(init.body)
            for a in sorted(_assigned(init) - always):
                out.append(f"{where}: self.{a} is set in __init__ only on some paths (inside an if, loop or "
                           "except): set it on every path")
        first_method = next((i for i, f in enumerate(cls.body)
                             if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))), len(cls.body))
        for stmt in cls.body[first_method:]:
            if isinstance(stmt, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                out.append(f"{where}: class attribute assigned after the first method (line {stmt.lineno})")
    for fname, tree in sorted(trees.items()):
        for n in ast.walk(tree):
            if (isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
                    and n.func.id in ("getattr", "setattr", "hasattr", "delattr") and len(n.args) >= 2
                    and isinstance(n.args[1], ast.Constant) and isinstance(n.args[1].value, str)):
                out.append(f"{fname}:{n.lineno}: {n.func.id}(..., {n.args[1].value!r}) switches on an attribute "
                           "name: give the object that attribute (set in __init__) or an interface")
    return out


def test_there_are_node_files():
    names = {f.name for f in NODE_FILES}
    assert {"common.py", "hand_driver.py", "safety_monitor.py", "policy_executor.py", "sample_collector.py",
            "learner.py", "bag_replay.py", "fleet_io.py"} <= names


@pytest.mark.parametrize("path", NODE_FILES, ids=lambda p: p.name)
def test_node_module_shape(path):
    # base classes (common.DexrlNode) are resolved across the package
    sources = {f.name: f.read_text() for f in NODE_FILES}
    found = [p for p in problems(sources) if p.startswith(path.name + ":")]
    assert not found, "\n".join(found)


# -- the checker itself ---------------------------------------------------------------------------

def _check(src, **more):
    return problems({"m.py": textwrap.dedent(src), **{k: textwrap.dedent(v) for k, v in more.items()}})


def test_checker_finds_state_first_set_outside_init():
    found = _check("""
        class A:
            def __init__(self):
                self.a = 1
            def go(self):
                self.a = 2
                self.b, (self.c, *self.d) = 1, (2, 3)
                self.e += 1
            def nested(self):
                def cb():
                    self.f = 1
                return cb
    """)
    for name in "bcdef":
        assert any(f"self.{name} is first assigned" in p for p in found), (name, found)
    assert not any("self.a " in p for p in found)


def test_checker_counts_a_closure_of_init_as_later():
    found = _check("""
        class A:
            def __init__(self):
                def cb():
                    self.late = 1
                self.cb = cb
    """)
    assert found == ["m.py: class A: self.late is first assigned in a function nested in __init__(), not in __init__"]


def test_checker_resolves_base_classes_across_files():
    base = """
        class Base:
            def __init__(self):
                self.shutdown_requested = False
    """
    sub = """
        import base
        class Sub(base.Base):
            def __init__(self):
                super().__init__()
            def stop(self):
                self.shutdown_requested = True
    """
    assert problems({"base.py": textwrap.dedent(base), "sub.py": textwrap.dedent(sub)}) == []
    assert problems({"sub.py": textwrap.dedent(sub)}) == [
        "sub.py: class Sub: self.shutdown_requested is first assigned in stop(), not in __init__"]


def test_checker_finds_state_set_on_some_paths_of_init():
    found = _check("""
        class A:
            def __init__(self, x):
                if x:
                    self.timer = 1
                if x:
                    self.both = 1
                else:
                    self.both = 2
                try:
                    self.tried = 1
                except ValueError:
                    raise
                for _ in range(3):
                    self.looped = 1
    """)
    assert sorted(found) == sorted([
        "m.py: class A: self.timer is set in __init__ only on some paths (inside an if, loop or except): "
        "set it on every path",
        "m.py: class A: self.looped is set in __init__ only on some paths (inside an if, loop or except): "
        "set it on every path"])


def test_checker_finds_class_attributes_mid_body_and_named_getattr():
    found = _check("""
        class A:
            LIMIT = 1
            def __init__(self):
                self.x = getattr(self, "y", None)
            TIMEOUT = 2.0
            def close(self):
                if hasattr(self, "x"):
                    setattr(self, "x", 0)
        def ok(mod, name):
            return getattr(mod, name)
    """)
    assert any("class attribute assigned after the first method (line 6)" in p for p in found), found
    assert not any("line 3" in p for p in found)
    for fn in ("getattr", "hasattr", "setattr"):
        assert any(f"{fn}(..., " in p for p in found), (fn, found)
    assert len(found) == 4, found
