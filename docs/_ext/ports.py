"""A Sphinx extension: every LeafSystem's page lists its ports, read from the system itself.

For each LeafSystem subclass of ``brach_drake`` that autodoc documents, the extension builds one instance
(:mod:`system_factories`), reads its input and output ports through pydrake (``num_input_ports``,
``get_input_port(i).get_name()``, ``.size()``, the abstract value's type) and appends a table of name,
size and meaning to the class's docstring. The meaning comes from the class docstring's port sections
(``Ports:``, ``Input ports:``, ``Output ports:``; one entry ``name`` (size): meaning per port), the one
source of a port's meaning.

Each of these is a warning (so a failure of the ``-W`` build):
- a port with no stated meaning, or a docstring size that differs from the built port's;
- a stated meaning for a port the system does not have (a stale docstring entry);
- a LeafSystem subclass of ``brach_drake`` with no factory, or whose factory fails;
- a LeafSystem subclass or a module of the package that no page documents (checked when the build ends).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

from sphinx.util import logging
from system_factories import FACTORIES, Fixtures

logger = logging.getLogger(__name__)

PACKAGE = "brach_drake"
_SECTIONS = {"Ports:", "Input ports:", "Output ports:", "Input port:", "Output port:"}
_PORT_ENTRY = re.compile(
    r"^\s+``(?P<name>[A-Za-z_][A-Za-z0-9_]*)``\s*(?:\((?P<size>[^)]*)\))?\s*:\s*(?P<meaning>\S.*)$"
)


def _leaf_system():
    from pydrake.systems.framework import LeafSystem

    return LeafSystem


def full_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def modules() -> list[str]:
    """Every module of the package (its packages included)."""
    package = importlib.import_module(PACKAGE)
    return [PACKAGE] + [info.name for info in pkgutil.walk_packages(package.__path__, PACKAGE + ".")]


def leaf_systems() -> dict[str, type]:
    """Every LeafSystem subclass defined in the package, by full name."""
    found: dict[str, type] = {}
    for name in modules():
        module = importlib.import_module(name)
        for obj in vars(module).values():
            if (
                inspect.isclass(obj)
                and obj.__module__ == module.__name__
                and issubclass(obj, _leaf_system())
            ):
                found[full_name(obj)] = obj
    return found


def docstring_ports(doc: str | None) -> dict[str, tuple[str | None, str]]:
    """The entries of a docstring's port sections (``Ports:``, ``Input ports:``, ``Output ports:``): per
    port name, the size stated in its parentheses (None if none) and its meaning. An entry is a line
    indented once under the heading, ``name`` (size): meaning, continued on more deeply indented lines."""
    entries: dict[str, tuple[str | None, str]] = {}
    lines = inspect.cleandoc(doc or "").splitlines()
    in_section, current = False, None
    for line in lines:
        if not line.strip():
            in_section = in_section and current is not None
            continue
        if not line.startswith((" ", "\t")):
            in_section, current = line.strip() in _SECTIONS, None
            continue
        if not in_section:
            continue
        m = _PORT_ENTRY.match(line)
        if len(line) - len(line.lstrip()) <= 4:  # a new entry, or a line that is not one
            current = m["name"] if m else None
            if m:
                entries[current] = (m["size"], m["meaning"].strip())
        elif current is not None:
            size, meaning = entries[current]
            entries[current] = (size, f"{meaning} {line.strip()}")
    return entries


def _port_size(system, port, direction: str) -> str:
    from pydrake.systems.framework import PortDataType

    if port.get_data_type() == PortDataType.kVectorValued:
        return str(port.size())
    value = port.Allocate() if direction == "output" else system.AllocateInputAbstract(port)
    # a C++ value type by its binding's name (Value𝓣list𝓣ExternallyAppliedSpatialForce𝓤𝓤: list[...]);
    # a Python object (Value[object]) by its default's class, unless that is None
    cpp = type(value).__name__.replace("𝓣", "[").replace("𝓤", "]").replace(",", ", ")
    inner = cpp[len("Value[") : -1] if cpp.startswith("Value[") else cpp
    if inner != "object":
        return f"abstract ({inner})"
    default = value.get_value()
    return "abstract (a Python object)" if default is None else f"abstract ({type(default).__name__})"


def read_ports(system) -> list[tuple[str, str, str]]:
    """(direction, name, size) of every port of a built system, inputs first, in declaration order."""
    ports = []
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        ports.append(("input", port.get_name(), _port_size(system, port, "input")))
    for i in range(system.num_output_ports()):
        port = system.get_output_port(i)
        ports.append(("output", port.get_name(), _port_size(system, port, "output")))
    return ports


def _cell(text: str) -> str:
    return text.replace("|", r"\|")


def ports_table(name: str, ports, meanings: dict[str, str]) -> list[str]:
    lines = [
        "",
        ".. list-table:: Ports (read from a built instance)",
        "   :header-rows: 1",
        "   :widths: 10 25 15 50",
        "",
        "   * - direction",
        "     - name",
        "     - size",
        "     - meaning",
    ]
    for direction, port, size in ports:
        meaning = meanings.get(port)
        if meaning is None:
            logger.warning("%s: %s port %r has no stated meaning (a 'Ports:' entry in the class docstring)",
                           name, direction, port, type="ports", subtype="meaning")
            meaning = "(no stated meaning)"
        lines += [f"   * - {direction}", f"     - ``{port}``", f"     - {size}", f"     - {_cell(meaning)}"]
    return lines + [""]


class _State:
    def __init__(self) -> None:
        self.fixtures = Fixtures()
        self.documented: set[str] = set()


_state = _State()


def plain_port_names(app, what, name, obj, options, lines) -> None:
    """Before napoleon: in a port section, an entry whose name is in double backquotes loses them, so
    napoleon renders the name as it renders an argument's (not as literal backquotes)."""
    in_section = False
    for i, line in enumerate(lines):
        if line.strip() and not line.startswith((" ", "\t")):
            in_section = line.strip() in _SECTIONS
        elif in_section and _PORT_ENTRY.match(line) and len(line) - len(line.lstrip()) <= 4:
            lines[i] = line.replace("``", "", 2)


def process_docstring(app, what, name, obj, options, lines) -> None:
    if what != "class" or not inspect.isclass(obj) or not issubclass(obj, _leaf_system()):
        return
    if not obj.__module__.startswith(PACKAGE + "."):
        return
    key = full_name(obj)
    if name != key:
        return  # a re-export (e.g. a package's): the table is on the class's own page
    _state.documented.add(key)
    factory = FACTORIES.get(key)
    if factory is None:
        logger.warning("%s: no factory in docs/_ext/system_factories.py, so its ports are not listed", key,
                       type="ports", subtype="factory")
        return
    try:
        system = factory(_state.fixtures)
    except Exception as e:  # any failure is reported as a warning, which fails the -W build
        logger.warning("%s: its factory failed: %r", key, e, type="ports", subtype="factory")
        return
    ports = read_ports(system)
    stated = docstring_ports(obj.__doc__)
    from_docstring = {port: meaning for port, (_, meaning) in stated.items()}
    names = {p for _, p, _ in ports}
    sizes = {p: size for _, p, size in ports}
    for port, (size, _) in stated.items():
        # the docstring's size is "6", "2: q2, q3", "abstract, optional", ...: check a leading integer
        m = re.match(r"\s*(\d+)\b", size or "")
        if m and port in sizes and m[1] != sizes[port]:
            logger.warning("%s: the class docstring says port %r has size %s, the built system %s", key,
                           port, m[1], sizes[port], type="ports", subtype="size")
    for port in sorted(set(from_docstring) - names):
        logger.warning("%s: the class docstring's port sections name a port %r the system does not have "
                       "(ports: %s)", key, port, ", ".join(sorted(names)), type="ports", subtype="stale")
    lines.extend(ports_table(key, ports, from_docstring))


def check_coverage(app, env) -> None:
    if not app.config.ports_check_coverage:
        return
    documented = set(env.get_domain("py").modules)
    for module in sorted(set(modules()) - documented):
        logger.warning("%s is a module that no page of the API reference documents (an automodule in "
                       "docs/api/)", module, type="ports", subtype="coverage")
    for key in sorted(set(leaf_systems()) - _state.documented):
        logger.warning("%s is a LeafSystem that no page of the API reference documents", key,
                       type="ports", subtype="coverage")
    for key in sorted(set(FACTORIES) - set(leaf_systems())):
        logger.warning("docs/_ext/system_factories.py has a factory for %s, which is not a LeafSystem of %s",
                       key, PACKAGE, type="ports", subtype="factory")


def setup(app):
    app.add_config_value("ports_check_coverage", True, "env")  # off only in the tests' one-page builds
    app.connect("autodoc-process-docstring", plain_port_names, priority=400)  # napoleon's is 500
    app.connect("autodoc-process-docstring", process_docstring)
    app.connect("env-check-consistency", check_coverage)
    return {"version": "1", "parallel_read_safe": False, "parallel_write_safe": True}
