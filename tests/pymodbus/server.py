#!/usr/bin/env python3
"""A pymodbus server (a Modbus implementation nobody here wrote) for the driver tests and the
benchmark: serves the register layout in a JSON file over TCP or RTU on a serial port.

Layout: {"units": {"2": {"holding": [w0, w1, ...], "input": [...]}, ...}}, one list per table,
wire address 0 first. Usage:
  server.py --layout FILE --tcp PORT
  server.py --layout FILE --serial PATH [--baud 115200] [--parity N]
Prints "ready" on stdout once it is about to serve.
"""
import argparse
import asyncio
import json
import logging
import sys

from pymodbus.datastore import (
    ModbusDeviceContext,
    ModbusSequentialDataBlock,
    ModbusServerContext,
)
from pymodbus.server import ModbusSerialServer, ModbusTcpServer


def block(words):
    # pymodbus data blocks start at address 1: wire address 0 is the block's first value.
    return ModbusSequentialDataBlock(1, list(words) if words else [0])


async def main():
    p = argparse.ArgumentParser()
    p.add_argument("--layout", required=True)
    p.add_argument("--tcp", type=int)
    p.add_argument("--serial")
    p.add_argument("--baud", type=int, default=115200)
    # pyserial cannot set parity on a pty (EINVAL); a pty ignores line settings anyway.
    p.add_argument("--parity", default="N")
    a = p.parse_args()
    # Requests the tests make fail on purpose (unknown units) would log tracebacks.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    with open(a.layout) as f:
        layout = json.load(f)
    devices = {
        int(unit): ModbusDeviceContext(hr=block(t.get("holding")), ir=block(t.get("input")))
        for unit, t in layout["units"].items()
    }
    context = ModbusServerContext(devices=devices, single=False)
    if a.tcp is not None:
        server = ModbusTcpServer(context, address=("127.0.0.1", a.tcp))
    else:
        server = ModbusSerialServer(
            context, port=a.serial, baudrate=a.baud, parity=a.parity, stopbits=1, bytesize=8
        )
    print("ready", flush=True)
    await server.serve_forever()


if __name__ == "__main__":
    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        sys.exit(0)
