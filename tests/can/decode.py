"""Decodes CAN frames with cantools (a third-party DBC decoder), for
drivers/odrive-can/tests/cantools.rs:

    python decode.py DBC < frames.jsonl

Each input line is {"id": 14, "data": "00002040"}; each output line is
{"name": "Set_Input_Torque_0", "signals": {"Input_Torque": 2.5}}.
"""

import json
import sys

import cantools


def main():
    db = cantools.database.load_file(sys.argv[1])
    for line in sys.stdin:
        frame = json.loads(line)
        message = db.get_message_by_frame_id(frame["id"])
        signals = message.decode(bytes.fromhex(frame["data"]), decode_choices=False)
        print(json.dumps({"name": message.name, "signals": signals}))


if __name__ == "__main__":
    main()
