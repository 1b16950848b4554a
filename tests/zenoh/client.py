"""A Zenoh session as a client of one endpoint only (multicast scouting off), as every
peer in this folder joins the gateway under test."""

import json

import zenoh


def open_client(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)
