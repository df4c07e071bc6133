#!/usr/bin/env python3
"""Flash and static RAM of the firmware ELF against the project's budgets, and where the bytes go.

    tools/firmware_size.py [ELF] [--json] [--modules] [--markdown]

Flash = .text + .data (what the bootloader writes), static RAM = .data + .bss + .noinit, read with
avr-size -A. Exits 1 when a hard limit is exceeded (make test fails the build then).

--modules adds a table of bytes per module (firmware/lib/<module>, main, the C runtime, libgcc, avr-libc):
the link map (firmware.map beside the ELF, written by the platform's builder) gives every input section
with its size and object; the ones from libgcc, avr-libc and the start-up file are counted as those. The
code LTO generated (the map's ltrans objects) is split by symbol: avr-nm -S -l names the source file of each
function (code LTO inlined counts in the function it was inlined into); tables, strings and variables without
a line are found by their definition in firmware/. Whatever is left in the ltrans sections (alignment) is shown
as such, so that the table adds up to the totals. --markdown prints that table for docs/firmware.md.
"""
import json
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

from gen_limits import SOURCE as CONFIG_H, read_defines

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ELF = ROOT / ".pio" / "build" / "yun_debian" / "firmware.elf"
SOURCES = ROOT / "firmware"

# Budgets (firmware issue): the goal is what the stock Bridge library needs for a REST server that does
# nothing else; the hard limit is half of the Yún's sketch flash and RAM (config.h: APP_SECTION_BYTES, RAM_BYTES).
_BOARD = {name: value for name, value, _ in read_defines(CONFIG_H.read_text())}
BUDGETS = {
    "flash": {"goal": 10172, "limit": _BOARD["APP_SECTION_BYTES"] // 2, "capacity": _BOARD["APP_SECTION_BYTES"]},
    "ram": {"goal": 1024, "limit": _BOARD["RAM_BYTES"] // 2, "capacity": _BOARD["RAM_BYTES"]},
}
RAM_BASE = 0x800000


def measure(elf):
    out = subprocess.run(["avr-size", "-A", "-d", str(elf)], check=True, capture_output=True, text=True).stdout
    sections = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    flash = sections.get(".text", 0) + sections.get(".data", 0)
    ram = sections.get(".data", 0) + sections.get(".bss", 0) + sections.get(".noinit", 0)
    return {"flash": flash, "ram": ram}


def report(sizes):
    rows = []
    for key, used in sizes.items():
        b = BUDGETS[key]
        rows.append(dict(what=key, bytes=used, goal=b["goal"], limit=b["limit"], capacity=b["capacity"],
                         within_goal=used <= b["goal"], within_limit=used <= b["limit"]))
    return rows


# ---- bytes per module ------------------------------------------------------------------------------------------
OUTPUT_SECTIONS = (".text", ".data", ".bss", ".noinit")
INPUT_LINE = re.compile(r"^ (\S+)?\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")


def map_sections(map_text):
    """Input sections of the output sections that take flash or RAM: (output, input, address, size, object)."""
    rows, output, pending = [], None, None
    body = map_text.split("Linker script and memory map", 1)[-1]
    for line in body.splitlines():
        head = re.match(r"^(\.\S+)", line)
        if head:
            output = head.group(1)
            continue
        if output not in OUTPUT_SECTIONS:
            continue
        only_name = re.match(r"^ (\.\S+)\s*$", line)
        if only_name:  # a long input section name: its address and size follow on the next line
            pending = only_name.group(1)
            continue
        m = INPUT_LINE.match(line)
        if m and not m.group(4).startswith("0x"):
            name = m.group(1) or pending
            size = int(m.group(3), 16)
            if name and size:
                rows.append((output, name, int(m.group(2), 16), size, m.group(4).strip()))
        pending = None
    return rows


def library_of(obj):
    """Module name for a non-LTO object, or None for LTO output (split by symbol)."""
    if "ltrans" in obj:
        return None
    if "crt" in Path(obj.split("(")[0]).name:
        return "C runtime (vectors, start-up)"
    if "libgcc" in obj:
        return "libgcc"
    if "/avr/lib/" in obj:
        return "avr-libc"
    m = re.search(r"lib(\w+)\.a\(", obj)
    return m.group(1) if m else obj


def module_of_path(path):
    """firmware/lib/<module>/... -> module, firmware/src/... -> main (wherever the checkout lies)."""
    m = re.search(r"(?:^|/)firmware/(?:lib/([^/]+)|(src))/", str(path))
    if not m:
        return None
    return m.group(1) or "main"


_definitions = None


def defined_in(name):
    """Module whose sources define a function, table or variable called name (None if no file does)."""
    global _definitions
    if _definitions is None:
        _definitions = [(f, f.read_text(errors="replace").splitlines()) for f in sorted(SOURCES.rglob("*.c*"))]
    n = re.escape(name)
    # file scope (no indentation), or a static inside a function
    variable = re.compile(r"^(?:[A-Za-z_]|\s+static\b)[\w:<> *,\"]*[ *,]" + n +
                          r"\s*(\[[^\]]*\]\s*)*(PROGMEM\b|=|;|,|__attribute__)")
    function = re.compile(r"^[A-Za-z][\w:<> *\"]*[ *]" + n + r"\s*\(")
    by_macro = re.compile(r"^[A-Z][A-Z0-9_]*\(\s*" + n + r"\s*,")  # e.g. STRING_DESC(product, ...)
    struct_end = re.compile(r"^\}\s*" + n + r"\s*;")  # static struct { ... } name;
    fn_pointer = re.compile(r"^static [\w ]+\(\s*\*\s*" + n + r"\s*\)\s*\(")  # static void (*name)(void);
    for f, lines in _definitions:
        if any(variable.search(line) or function.search(line) or by_macro.search(line) or struct_end.search(line)
               or fn_pointer.search(line)
               for line in lines):
            return module_of_path(f)
    return None


_vector_names = None


def vector_module(name):
    """Module whose sources hold the ISR of __vector_N (named by the device header: USB_COM_vect is 11)."""
    global _vector_names
    m = re.match(r"__vector_(\d+)$", name)
    if not m:
        return None
    if _vector_names is None:
        header = Path("/usr/lib/avr/include/avr/iom32u4.h")
        text = header.read_text(errors="replace") if header.exists() else ""
        _vector_names = {int(n): v for v, n in re.findall(r"#define\s+(\w+_vect)_num\s+(\d+)", text)}
    vect = _vector_names.get(int(m.group(1)))
    if vect is None:
        return None
    defined_in("")  # loads the sources
    for f, lines in _definitions:
        if any(re.match(r"^ISR\(\s*" + vect + r"\b", line) for line in lines):
            return module_of_path(f)
    return None


def plain_name(sym):
    """C++ name without LTO's decorations: '_ZL4ser1.lto_priv.62' -> 'ser1', 'f(int) [clone .part.1]' -> 'f'."""
    sym = re.sub(r"\s*\[clone [^\]]*\]", "", sym)
    sym = re.sub(r"\.(lto_priv|constprop|part|isra)\.\d+", "", sym)
    m = re.match(r"_ZL\d+(\w+)", sym)
    if m:
        sym = m.group(1)
    return sym


def nm_symbols(elf):
    out = subprocess.run(["avr-nm", "-S", "-l", "-C", "--defined-only", str(elf)], check=True,
                         capture_output=True, text=True).stdout
    syms = []
    for line in out.splitlines():
        m = re.match(r"^([0-9a-f]+) ([0-9a-f]+) (\w) (.*?)(?:\t(\S+):\d+)?$", line)
        if m:
            syms.append((int(m.group(1), 16), int(m.group(2), 16), m.group(3), m.group(4), m.group(5)))
    return syms


def code_lines(elf):
    """{address: (bytes, source path or None)} of every instruction, from avr-objdump -d -l: inlined code keeps
    the line (and so the file) it was written in."""
    out = subprocess.run(["avr-objdump", "-d", "-l", str(elf)], check=True, capture_output=True, text=True).stdout
    lines, src = {}, None
    for line in out.splitlines():
        if re.match(r"^[0-9a-f]+ <.*>:$", line):
            src = None  # a new symbol: data has no line of its own
            continue
        m = re.match(r"^(/\S+):\d+", line)
        if m:
            src = m.group(1)
            continue
        m = re.match(r"^\s+([0-9a-f]+):\t((?:[0-9a-f]{2} )+)", line)
        if m:
            lines[int(m.group(1), 16)] = (len(m.group(2).split()), src)
    return lines


def modules(elf):
    """{module: {"flash": B, "ram": B, "symbols": [(bytes, name), ...]}} adding up to the measured totals."""
    map_file = Path(elf).with_suffix(".map")
    if not map_file.exists():
        raise FileNotFoundError(f"{map_file} not found (the builder writes it beside the ELF)")
    sections = map_sections(map_file.read_text(errors="replace"))
    syms = nm_symbols(elf)
    code = code_lines(elf)
    result = defaultdict(lambda: {"flash": 0, "ram": 0, "symbols": []})
    data_size = sum(s[3] for s in sections if s[0] == ".data")

    def add(module, out, size, name):
        entry = result[module]
        if out == ".text":
            entry["flash"] += size
        else:  # .data costs both (its initial values are in flash), .bss and .noinit RAM only
            entry["ram"] += size
            if out == ".data":
                entry["flash"] += size
        entry["symbols"].append((size, name))

    by_function_module = {}
    for _addr, _size, _kind, name, path in syms:
        if path and module_of_path(path):
            by_function_module[plain_name(name).split("(")[0]] = module_of_path(path)

    for out, name, addr, size, obj in sections:
        lib = library_of(obj)
        if lib:
            add(lib, out, size, f"{name} {Path(obj).name}")
            continue
        # LTO output: split by the symbols inside this input section
        base = addr if out == ".text" else addr
        covered = 0
        for saddr, ssize, _kind, sname, path in syms:
            if ssize == 0 or not (base <= saddr < base + size):
                continue
            if out == ".text" and saddr >= RAM_BASE:
                continue
            pname = plain_name(sname)
            # NOTE: a variable's line from avr-nm -l is not always its own: look its definition up first
            module = defined_in(pname) if out != ".text" else None
            if module is None and path:
                module = module_of_path(path) or ("avr-libc" if "/usr/lib/avr/" in path else None)
            if sname.startswith("__") and not (path and module):
                module = vector_module(sname) or "libgcc"
            if module is None:  # a PSTR string ("f(...)::__c") or a table: where its function or name is defined
                owner = pname.split("::")[0].split("(")[0]
                module = by_function_module.get(owner) or defined_in(owner)
            covered += ssize
            lined = out == ".text" and any(code.get(a, (0, None))[1] for a in range(saddr, saddr + ssize, 2))
            if lined:
                # code: each instruction to the module of the line it came from (inlined code included); one
                # without a line (an ISR's register saves) to the module most of the function came from
                split = defaultdict(int)
                unlined = 0
                a = saddr
                while a < saddr + ssize:
                    n, path = code.get(a, (2, None))
                    if path is None and (module is None or module == "libgcc"):
                        unlined += n
                    else:
                        split[(path and module_of_path(path)) or
                              ("avr-libc" if path and "/usr/lib/avr/" in path else module or "unattributed")] += n
                    a += n
                if unlined:
                    owner = max(split, key=split.get)
                    split[owner] += unlined
                    if module is None or module == "libgcc":
                        module = owner
                for mod, n in split.items():
                    add(mod, out, n, sname if mod == module else "in " + plain_name(sname).split("(")[0])
                continue
            add(module or "unattributed", out, ssize, sname)
        if size > covered:
            add("alignment and unnamed", out, size - covered, f"{name} gaps")
    result = dict(result)
    # a sanity check: the split adds up to the sections it came from
    total_flash = sum(m["flash"] for m in result.values())
    text = sum(s[3] for s in sections if s[0] == ".text")
    assert total_flash == text + data_size, (total_flash, text, data_size)
    return result


def module_rows(mods):
    rows = []
    for name, m in sorted(mods.items(), key=lambda kv: (-kv[1]["flash"], kv[0])):
        top = sorted(m["symbols"], reverse=True)[:3]
        rows.append(dict(module=name, flash=m["flash"], ram=m["ram"],
                         largest=[f"{plain_name(n).split('(')[0]} {b}" for b, n in top]))
    return rows


def print_modules(rows, markdown):
    if markdown:
        print("| module | flash (B) | static RAM (B) | largest symbols (B) |")
        print("|---|---:|---:|---|")
        for r in rows:
            print(f"| `{r['module']}` | {r['flash']:,} | {r['ram']:,} | {', '.join(r['largest'])} |")
        print(f"| **total** | **{sum(r['flash'] for r in rows):,}** | **{sum(r['ram'] for r in rows):,}** | |")
        return
    print(f"{'module':32s} {'flash':>7s} {'RAM':>6s}  largest symbols (B)")
    for r in rows:
        print(f"{r['module']:32s} {r['flash']:7d} {r['ram']:6d}  {', '.join(r['largest'])}")
    print(f"{'total':32s} {sum(r['flash'] for r in rows):7d} {sum(r['ram'] for r in rows):6d}")


def main(argv):
    args = [a for a in argv if not a.startswith("--")]
    elf = Path(args[0]) if args else DEFAULT_ELF
    if not elf.exists():
        print(f"firmware_size: {elf} not found (build it with `make build`)", file=sys.stderr)
        return 2
    sizes = measure(elf)
    rows = report(sizes)
    want_modules = "--modules" in argv or "--markdown" in argv
    mods = None
    if want_modules:
        split = modules(elf)
        # what avr-size counts beyond the map's input sections (the padding of an odd .text to a word)
        rest = {"flash": sizes["flash"] - sum(m["flash"] for m in split.values()),
                "ram": sizes["ram"] - sum(m["ram"] for m in split.values())}
        if rest["flash"] or rest["ram"]:
            pad = split.setdefault("alignment and unnamed", {"flash": 0, "ram": 0, "symbols": []})
            pad["flash"] += rest["flash"]
            pad["ram"] += rest["ram"]
            pad["symbols"].append((rest["flash"], "section padding"))
        mods = module_rows(split)
    if "--json" in argv:
        print(json.dumps({"budgets": rows, "modules": mods} if want_modules else rows))
    else:
        if mods:
            print_modules(mods, "--markdown" in argv)
        for r in rows:
            verdict = "within goal" if r["within_goal"] else ("over goal" if r["within_limit"] else "OVER LIMIT")
            print(f"firmware {r['what']:5s}: {r['bytes']:6d} B  ({100 * r['bytes'] / r['capacity']:4.1f} % of "
                  f"{r['capacity']})  goal {r['goal']} B, limit {r['limit']} B: {verdict}")
    return 0 if all(r["within_limit"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
