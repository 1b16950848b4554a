"""Decodes a candump -L capture of CANopen traffic with the `canopen` package (PyPI), a
third-party CANopen stack, and our EDS (drivers/cia402/ugv-cia402.eds), for
drivers/cia402/tests/canopen_peer.rs:

    python canopen_decode.py EDS NODE[,NODE...] [--expect FILE] < capture.log

For each node, canopen's object dictionary is loaded from the EDS and its PDO maps are read
from it (what `node.tpdo.read(from_od=True)` does against a real drive's defaults); each
captured frame is handed to canopen's Network as it would arrive from the bus. Prints one
JSON object per line: the PDOs as canopen decoded them (by object name), the SDO transfers
with each object's name and value decoded by the OD's own data type, NMT commands,
heartbeats, and SYNCs. With --expect, compares them instead with FILE's lines (what our own
codec decoded from the same capture; each expected key must match, and every SDO object
must have a name in the EDS), prints a summary and exits 1 on any difference.
"""

import json
import sys

import canopen
from canopen.sdo.constants import (REQUEST_ABORTED, REQUEST_DOWNLOAD, REQUEST_UPLOAD,
                                   RESPONSE_DOWNLOAD, RESPONSE_UPLOAD)


def sdo(node, od, data, direction):
    cs, index, sub = data[0], int.from_bytes(data[1:3], "little"), data[3]
    entry = od.get_variable(index, sub)
    name = entry.name if entry is not None else None
    out = {"kind": "sdo", "direction": direction, "node": node, "index": index, "subindex": sub, "name": name}
    command = cs & 0xE0
    if command == REQUEST_ABORTED:
        out["abort"] = int.from_bytes(data[4:8], "little")
    elif (direction == "request" and command == REQUEST_DOWNLOAD) or (direction == "response" and command == RESPONSE_UPLOAD):
        size = 4 - ((cs >> 2) & 3) if cs & 1 else 4
        out["value"] = entry.decode_raw(bytes(data[4:4 + size])) if entry is not None else None
    else:
        out["ack"] = {REQUEST_UPLOAD: "upload", RESPONSE_DOWNLOAD: "downloaded"}.get(command, hex(cs))
    return out


def main():
    eds, nodes = sys.argv[1], [int(n) for n in sys.argv[2].split(",")]
    network = canopen.Network()
    decoded = []
    remotes = {}
    for n in nodes:
        node = canopen.RemoteNode(n, eds)
        network.add_node(node)
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        remotes[n] = node
        for pdos, kind in ((node.tpdo, "tpdo"), (node.rpdo, "rpdo")):
            for pdo in pdos.map.values():
                if pdo.enabled and pdo.cob_id:
                    def callback(m, kind=kind, n=n):
                        decoded.append({"kind": kind, "node": n, "cob_id": m.cob_id, "name": m.name,
                                        "values": {v.name: v.raw for v in m.map}})
                    pdo.add_callback(callback)
                    # canopen's RPDO maps only listen when told to; a sniffer listens to both.
                    network.subscribe(pdo.cob_id, pdo.on_message)
    for line in sys.stdin:
        parts = line.split()
        if len(parts) < 3 or "#" not in parts[2]:
            continue
        stamp = float(parts[0].strip("()"))
        can_id, hexdata = parts[2].split("#")
        can_id, data = int(can_id, 16), bytes.fromhex(hexdata)
        function, node = can_id & 0x780, can_id & 0x7F
        if can_id == 0x000:
            decoded.append({"kind": "nmt", "command": data[0], "node": data[1]})
        elif can_id == 0x080:
            decoded.append({"kind": "sync"})
        elif function == 0x080 and node in remotes:
            code, register = int.from_bytes(data[0:2], "little"), data[2]
            decoded.append({"kind": "emcy", "node": node, "code": code, "register": register,
                            "description": canopen.emcy.EmcyError(code, register, data[3:], stamp).get_desc()})
        elif function == 0x600 and node in remotes:
            decoded.append(sdo(node, remotes[node].object_dictionary, data, "request"))
        elif function == 0x580 and node in remotes:
            decoded.append(sdo(node, remotes[node].object_dictionary, data, "response"))
        elif function == 0x700 and node in remotes:
            decoded.append({"kind": "heartbeat", "node": node, "state": data[0]})
        else:
            network.notify(can_id, data, stamp)
    if "--expect" in sys.argv:
        with open(sys.argv[sys.argv.index("--expect") + 1]) as f:
            expected = [json.loads(line) for line in f if line.strip()]
        mismatches = [f"{len(decoded)} decoded, {len(expected)} expected"] if len(decoded) != len(expected) else []
        for i, (got, want) in enumerate(zip(decoded, expected)):
            if any(got.get(k) != v for k, v in want.items()) or (got["kind"] == "sdo" and got["name"] is None):
                mismatches.append(f"frame {i}: canopen {got}, ours {want}")
        kinds = {}
        for d in decoded:
            kinds[d["kind"]] = kinds.get(d["kind"], 0) + 1
        print(json.dumps({"decoded": kinds, "mismatches": mismatches[:5]}))
        sys.exit(1 if mismatches else 0)
    for d in decoded:
        print(json.dumps(d))


if __name__ == "__main__":
    main()
