"""The input contract every ``bake``/``render`` run must keep, checked from the outside.

Independent of ``addon/``: the EXR reader below decodes the files with the standard library
(the scanline ZIP layout of OpenEXR), so a wrong writer cannot hide behind its own reader.
"""

import json
import os
import re
import struct
import zlib
from pathlib import Path

import numpy as np

EXIT_CODES = {0, 1, 2, 3, 130}  # success, bad input, usage, some frames failed (--keep-going), interrupted
README = Path(__file__).resolve().parents[2] / "README.md"


def contract_table(readme=README):
    """{outcome: [message fragments]} from the README's input-contract table (its rows'
    backticked fragments in the last column), so the fuzz test keeps the table true."""
    text = Path(readme).read_text(encoding="utf-8")
    section = text[text.index("The input contract."):]
    section = section[:section.index("\n## ")]
    table = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("| ") else []
        if len(cells) >= 3 and cells[0] not in ("outcome", "---"):
            outcome = cells[0].split()[0]
            table.setdefault(outcome, []).extend(re.findall(r"`([^`]+)`", cells[-1]))
    return table


def read_exr(path):
    """Pixels (H, W, 3) float64 of a scanline RGB float32 EXR (NO or ZIP compression), bottom row first."""
    data = Path(path).read_bytes()
    magic, _version = struct.unpack_from("<ii", data, 0)
    assert magic == 20000630, f"{path}: not an OpenEXR file"
    at, attributes = 8, {}
    while data[at] != 0:
        name_end = data.index(b"\0", at)
        kind_end = data.index(b"\0", name_end + 1)
        size = struct.unpack_from("<i", data, kind_end + 1)[0]
        attributes[data[at:name_end].decode()] = data[kind_end + 5:kind_end + 5 + size]
        at = kind_end + 5 + size
    at += 1
    x0, y0, x1, y1 = struct.unpack("<iiii", attributes["dataWindow"])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    channels, entry = [], attributes["channels"]
    while entry[0] != 0:
        end = entry.index(b"\0")
        channels.append((entry[:end].decode(), struct.unpack_from("<i", entry, end + 1)[0]))
        entry = entry[end + 17:]
    assert [kind for _, kind in channels] == [2] * len(channels), f"{path}: not float32 channels"
    compression = attributes["compression"][0]
    lines = 16 if compression == 3 else 1
    blocks = (height + lines - 1) // lines
    offsets = struct.unpack_from(f"<{blocks}Q", data, at)
    rows = []
    for offset in offsets:
        y, size = struct.unpack_from("<ii", data, offset)
        raw = data[offset + 8:offset + 8 + size]
        count = min(lines, y1 - y + 1)
        if compression == 3 and size < count * width * 4 * len(channels):
            raw = _unpredict(zlib.decompress(raw))
        rows.append(np.frombuffer(raw, "<f4").reshape(count, len(channels), width))
    planes = np.concatenate(rows)  # (H, C, W), top row first
    names = [name for name, _ in channels]
    rgb = np.stack([planes[:, names.index(c), :] for c in "RGB"], axis=2)
    return rgb[::-1].astype(np.float64)


def _unpredict(raw):
    delta = np.frombuffer(raw, np.uint8).astype(np.int64)
    delta[1:] -= 128
    data = (np.cumsum(delta) & 0xFF).astype(np.uint8)
    half = (len(data) + 1) // 2
    out = np.empty(len(data), np.uint8)
    out[0::2], out[1::2] = data[:half], data[half:]
    return out.tobytes()


def files_under(root):
    """Every file under ``root`` (paths relative to it), as a set of strings."""
    root = Path(root)
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() or p.is_symlink()}


def check_bake(rc, stdout, stderr, raised, sandbox, out, before):
    """Problems (strings) with one ``bake`` run; empty when it kept the contract.

    sandbox: the folder all of the run's files may appear in (the scene, ``out``); before: the
    files in it before the run; raised: a traceback when the command raised instead of returning.
    """
    problems = _common(rc, stdout, stderr, raised)
    new = files_under(sandbox) - before
    out_rel = os.path.relpath(out, sandbox)
    outside = sorted(f for f in new if not (out_rel == "." or f.startswith(out_rel + "/")))
    if outside:
        problems.append(f"files outside --out: {outside[:5]}")
    if any(Path(f).name.startswith(".tmp-") for f in new):
        problems.append("temporary files left behind")
    report_path = Path(out) / "bake.json"
    exrs = {str(Path(sandbox) / f) for f in new if f.endswith(".exr")}
    if rc == 0 and not report_path.is_file():
        problems.append("exit 0 without bake.json")
    if not report_path.is_file():
        if exrs:
            problems.append(f"EXR files without bake.json: {sorted(exrs)[:3]}")
        return problems
    try:
        report = json.loads(report_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        return problems + [f"bake.json unreadable: {error}"]
    listed = {os.path.normpath(r["exr"]) for f in report.get("frames", []) for r in f["receivers"].values()}
    failed = report.get("failed") or []
    failed = [failed] if isinstance(failed, dict) else failed
    left = {os.path.normpath(os.path.join(out, f)) for entry in failed for f in entry.get("files", [])
            if f.endswith(".exr")}
    unlisted = sorted({os.path.normpath(e) for e in exrs} - listed - left)
    if unlisted:
        problems.append(f"EXR files not listed in bake.json: {unlisted[:3]}")
    warnings = report.get("warnings", [])
    for frame in report.get("frames", []):
        for name, receiver in frame["receivers"].items():
            try:
                image = read_exr(receiver["exr"])
            except (OSError, AssertionError, ValueError, struct.error, zlib.error) as error:
                problems.append(f"unreadable EXR {receiver['exr']}: {error}")
                continue
            if not np.all(np.isfinite(image)):
                problems.append(f"non-finite texels in {receiver['exr']}")
            elif image.min() < 0.0:
                problems.append(f"negative irradiance in {receiver['exr']}")
            elif image.max() == 0.0 and not any(f"frame {frame['frame']}: {name}: " in w for w in warnings):
                problems.append(f"all-zero bake of {name!r} at frame {frame['frame']} without a warning naming it")
    return problems


def check_render(rc, stdout, stderr, raised, sandbox, out, before):
    """Problems with one ``render`` run (see ``check_bake``)."""
    problems = _common(rc, stdout, stderr, raised)
    new = files_under(sandbox) - before
    target = os.path.relpath(out, sandbox)
    if set(new) - {target}:
        problems.append(f"files other than --out: {sorted(set(new) - {target})[:5]}")
    if rc == 0:
        try:
            image = read_exr(out)
            if not np.all(np.isfinite(image)):
                problems.append("non-finite pixels in the render")
        except (OSError, AssertionError, ValueError, struct.error, zlib.error) as error:
            problems.append(f"exit 0 but the render is unreadable: {error}")
    elif target in new:
        problems.append(f"exit {rc} but {target} was written")
    return problems


def _common(rc, stdout, stderr, raised):
    problems = []
    if raised:
        problems.append(f"the command raised: {raised.strip().splitlines()[-1]}")
    if rc not in EXIT_CODES:
        problems.append(f"exit code {rc!r}")
    if "Traceback" in stdout + stderr:
        problems.append("a traceback in the output")
    ours = [line for line in stderr.splitlines() if line.strip() and not line.startswith("EGL Error")]
    if rc == 1 and not (len(ours) == 1 and re.match(r"caustic_volumes: (error|internal error): ", ours[0])):
        problems.append(f"exit 1 without exactly one error line: {ours[:3]}")
    if rc == 2 and not (ours and ours[-1].startswith("blender --command caustic_volumes")):
        problems.append(f"exit 2 without a usage line: {ours[:3]}")
    if any("internal error" in line for line in ours):
        problems.append(f"an internal error: {ours[-1]}")
    if any("RuntimeWarning" in line for line in ours):
        problems.append(f"a numpy warning: {ours[:2]}")
    table = contract_table()
    if rc == 1 and ours and not any(f in ours[-1] for f in table["refused"]):
        problems.append(f"an error the README's input contract does not list: {ours[-1]}")
    for line in stdout.splitlines():
        if line.startswith("caustic_volumes: warning: ") and not any(f in line for f in table["warned"]):
            problems.append(f"a warning the README's input contract does not list: {line}")
    return problems
