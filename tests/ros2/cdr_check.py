#!/usr/bin/env python3
"""Checks CDR bytes produced by the Rust side against rosidl (rclpy, Fast CDR).

usage: cdr_check.py [--lax-padding] [--dump OUT.json] CASES.json

--dump writes {name: hex} of rosidl's own serialization of every case (raw, padding as
Fast CDR left it), so the Rust side can deserialize rosidl's bytes too.

CASES.json is a list of
    {"name": str, "type": "AgentState" | "Control" | "ControllerState" | "Clock",
     "fields": {...}, "hex": "<serialized message, with the 4-byte encapsulation header>"}
with "fields" mirroring the message: nested messages as objects (stamp as
{"sec": .., "nanosec": ..}), arrays as lists, floats as numbers or the strings
"nan", "inf", "-inf". Clock is rosgraph_msgs/msg/Clock ({"clock": {"sec", "nanosec"}});
the others are mas_msgs/msg/*.

For each case both directions are checked:
  * rclpy.serialization.serialize_message(fields) must equal "hex";
  * rclpy.serialization.deserialize_message("hex") must equal "fields"
    (floats bit for bit, compared through struct.pack).
Fast CDR does not initialise alignment padding, so rosidl's padding bytes are
garbage: they are left out of the comparison and shown as 00 in the output.
And rmw_serialize returns its size *estimate* as the length, which counts
alignment for the elements of empty sequences, so rosidl's bytes may end in a
few slack bytes after the real CDR stream: they are cut off (a case must not
have them).
The case's own padding bytes must be zero (as RustDDS writes them), unless
--lax-padding is given. The padding positions come from a small CDR layout
walker here, which is itself checked against rosidl's bytes on every case.

Prints "ok NAME" or "MISMATCH NAME: ours=<hex> rosidl=<hex>" (plus an indented
detail line) per case, then "N passed, M failed"; exits 1 if any case failed
(2 on a malformed CASES.json). Needs tests/ros2/env.sh sourced.
"""

import json
import struct
import sys

from rclpy.serialization import deserialize_message, serialize_message

from mas_msgs.msg import AgentState, Control, ControllerState
from rosgraph_msgs.msg import Clock

TYPES = {
    "AgentState": AgentState,
    "Control": Control,
    "ControllerState": ControllerState,
    "Clock": Clock,
}

# rosidl type name -> (struct format, size)
PRIMITIVES = {
    "boolean": ("?", 1),
    "octet": ("B", 1),
    "byte": ("B", 1),
    "char": ("B", 1),
    "uint8": ("B", 1),
    "int8": ("b", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float": ("f", 4),
    "double": ("d", 8),
}
FLOATS = {"float", "double"}


class CaseError(Exception):
    """The case itself is malformed (bad field name, value of wrong kind...)."""


def msg_class(type_name):
    """'builtin_interfaces/Time' -> the Python message class."""
    pkg, name = type_name.split("/")
    module = __import__(f"{pkg}.msg", fromlist=[name])
    return getattr(module, name)


def parse_type(t):
    """rosidl field type -> ('prim'|'string'|'msg', base, kind, bound) with kind 'one'|'seq'|'array'."""
    kind, n = "one", None
    if t.startswith("sequence<"):
        inner = t[len("sequence<"):-1]
        if "," in inner:
            inner = inner.split(",")[0].strip()
        t, kind = inner, "seq"
    elif t.endswith("]") and "[" in t:
        t, n = t[:-1].split("[")
        kind, n = "array", int(n)
    if t in PRIMITIVES:
        cat = "prim"
    elif t == "string" or t.startswith("string<"):
        cat = "string"
    elif "/" in t:
        cat = "msg"
    else:
        raise CaseError(f"unsupported field type {t!r}")
    return cat, t, kind, n


def to_float(v, where):
    if isinstance(v, str):
        s = v.strip().lower()
        if s in ("nan", "inf", "-inf", "+inf"):
            return float(s)
        raise CaseError(f"{where}: float string must be nan, inf or -inf, got {v!r}")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CaseError(f"{where}: expected a number, got {v!r}")
    return float(v)


def to_int(v, where):
    if isinstance(v, bool) or not isinstance(v, int):
        raise CaseError(f"{where}: expected an integer, got {v!r}")
    return v


def convert_prim(base, v, where):
    if base in FLOATS:
        return to_float(v, where)
    if base == "boolean":
        if not isinstance(v, bool):
            raise CaseError(f"{where}: expected true/false, got {v!r}")
        return v
    return to_int(v, where)


def build(cls, fields, where):
    """JSON object -> message instance of cls."""
    if not isinstance(fields, dict):
        raise CaseError(f"{where}: expected an object, got {fields!r}")
    types = cls.get_fields_and_field_types()
    unknown = set(fields) - set(types)
    if unknown:
        raise CaseError(f"{where}: unknown field(s) {sorted(unknown)} for {cls.__name__} (has {list(types)})")
    missing = [f for f in types if f not in fields]
    if missing:
        raise CaseError(f"{where}: missing field(s) {missing} for {cls.__name__}")
    msg = cls()
    for name, t in types.items():
        cat, base, kind, _ = parse_type(t)
        v, w = fields[name], f"{where}.{name}"

        def one(x, w2):
            if cat == "prim":
                return convert_prim(base, x, w2)
            if cat == "string":
                if not isinstance(x, str):
                    raise CaseError(f"{w2}: expected a string")
                return x
            return build(msg_class(base), x, w2)

        if kind == "one":
            val = one(v, w)
        else:
            if not isinstance(v, list):
                raise CaseError(f"{w}: expected a list, got {v!r}")
            val = [one(x, f"{w}[{i}]") for i, x in enumerate(v)]
        try:
            setattr(msg, name, val)
        except (AssertionError, TypeError, ValueError) as e:
            raise CaseError(f"{w}: rejected by {cls.__name__}: {e}") from None
    return msg


class Encoder:
    """Plain little-endian CDR (XCDR1, what ROS 2 uses) with zeroed padding."""

    def __init__(self):
        self.body = bytearray()
        self.pad = []  # body offsets that are alignment padding

    def align(self, n):
        while len(self.body) % n:
            self.pad.append(len(self.body))
            self.body.append(0)

    def prim(self, base, v):
        fmt, size = PRIMITIVES[base]
        self.align(size)
        self.body += struct.pack("<" + fmt, v)

    def string(self, s):
        b = s.encode("utf-8") + b"\0"
        self.prim("uint32", len(b))
        self.body += b

    def message(self, msg):
        for name, t in type(msg).get_fields_and_field_types().items():
            cat, base, kind, _ = parse_type(t)
            v = getattr(msg, name)
            items = [v] if kind == "one" else list(v)
            if kind == "seq":
                self.prim("uint32", len(items))
            for x in items:
                if cat == "prim":
                    self.prim(base, x)
                elif cat == "string":
                    self.string(x)
                else:
                    self.message(x)

    def result(self):
        """(bytes with header, set of padding offsets in those bytes)."""
        return b"\x00\x01\x00\x00" + bytes(self.body), {4 + p for p in self.pad}


def bits(base, v):
    return struct.pack("<" + PRIMITIVES[base][0], v)


def compare(msg, fields, cls, where):
    """Deserialized msg vs the case's fields; returns a difference string or None."""
    for name, t in cls.get_fields_and_field_types().items():
        cat, base, kind, _ = parse_type(t)
        got, want, w = getattr(msg, name), fields[name], f"{where}.{name}"
        if kind == "one":
            got, want = [got], [want]
        else:
            got = list(got)
            if len(got) != len(want):
                return f"{w}: length {len(got)}, expected {len(want)}"
        for i, (g, x) in enumerate(zip(got, want)):
            wi = w if kind == "one" else f"{w}[{i}]"
            if cat == "prim":
                x = convert_prim(base, x, wi)
                if bits(base, g) != bits(base, x):
                    return f"{wi}: got {g!r}, expected {x!r}"
            elif cat == "string":
                if g != x:
                    return f"{wi}: got {g!r}, expected {x!r}"
            else:
                d = compare(g, x, msg_class(base), wi)
                if d:
                    return d
    return None


def check(case):
    """Returns (ok, ours_hex, rosidl_hex, detail)."""
    name = case.get("name", "?")
    tname = case.get("type")
    if tname not in TYPES:
        raise CaseError(f"type {tname!r} is not one of {sorted(TYPES)}")
    cls = TYPES[tname]
    try:
        ours = bytes.fromhex("".join(str(case.get("hex", "")).split()))
    except ValueError as e:
        raise CaseError(f"bad hex: {e}") from None
    msg = build(cls, case.get("fields"), name)

    # Serialize direction.
    rosidl = serialize_message(msg)
    ref, pad = Encoder(), None
    ref.message(msg)
    ref, pad = ref.result()
    # rmw_fastrtps' rmw_serialize reports the *estimated* size as the length,
    # and the estimate counts alignment for the elements of empty sequences:
    # rosidl's bytes can end in a few slack bytes past the real CDR stream.
    if len(ref) > len(rosidl) or any(a != b for i, (a, b) in enumerate(zip(ref, rosidl)) if i not in pad):
        raise RuntimeError(f"cdr_check's layout walker disagrees with rosidl for {tname}: "
                           f"walker={ref.hex()} rosidl={rosidl.hex()} (a bug in cdr_check.py)")
    rosidl = rosidl[:len(ref)]
    DUMP[name] = rosidl.hex()
    shown = ref.hex()  # rosidl's bytes with padding zeroed (they equal ref there)
    if len(ours) != len(rosidl):
        return False, ours.hex(), shown, f"serialize: length {len(ours)} bytes, rosidl {len(rosidl)}"
    for i in range(len(ours)):
        if i in pad:
            continue
        if ours[i] != rosidl[i]:
            return False, ours.hex(), shown, f"serialize: first difference at byte {i} (body offset {i - 4})"
    if not LAX_PADDING:
        nz = [i for i in sorted(pad) if ours[i] != 0]
        if nz:
            return False, ours.hex(), shown, f"serialize: nonzero alignment padding at byte(s) {nz}"

    # Deserialize direction.
    try:
        back = deserialize_message(ours, cls)
    except Exception as e:  # noqa: BLE001 - any failure is a mismatch
        return False, ours.hex(), shown, f"deserialize: {type(e).__name__}: {e}"
    d = compare(back, case["fields"], cls, name)
    if d:
        return False, ours.hex(), shown, f"deserialize: {d}"
    return True, ours.hex(), shown, None


LAX_PADDING = False
DUMP = {}


def main(argv):
    global LAX_PADDING
    args = [a for a in argv[1:] if a != "--lax-padding"]
    LAX_PADDING = len(args) != len(argv) - 1
    dump = None
    if "--dump" in args:
        i = args.index("--dump")
        if i + 1 >= len(args):
            print("cdr_check: --dump needs a file", file=sys.stderr)
            return 2
        dump = args[i + 1]
        del args[i:i + 2]
    if len(args) != 1 or args[0] in ("-h", "--help"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    try:
        with open(args[0], encoding="utf-8") as f:
            cases = json.load(f)
    except (OSError, ValueError) as e:
        print(f"cdr_check: cannot read {args[0]}: {e}", file=sys.stderr)
        return 2
    if not isinstance(cases, list):
        print(f"cdr_check: {args[0]} must hold a JSON list of cases", file=sys.stderr)
        return 2
    passed = failed = 0
    for i, case in enumerate(cases):
        name = case.get("name", f"#{i}") if isinstance(case, dict) else f"#{i}"
        try:
            if not isinstance(case, dict):
                raise CaseError("a case must be a JSON object")
            ok, ours, rosidl, detail = check(case)
        except CaseError as e:
            raw = str(case.get("hex", "")) if isinstance(case, dict) else ""
            ok, ours, rosidl, detail = False, "".join(raw.split()), "-", f"bad case: {e}"
        if ok:
            passed += 1
            print(f"ok {name}")
        else:
            failed += 1
            print(f"MISMATCH {name}: ours={ours} rosidl={rosidl}")
            print(f"    {detail}")
    print(f"{passed} passed, {failed} failed")
    if dump:
        with open(dump, "w", encoding="utf-8") as f:
            json.dump(DUMP, f, indent=1)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
