#!/usr/bin/env python3
"""The pymodbus client (sync, its fastest) polling one block of input registers, one request at
a time, for the Modbus benchmark: prints one JSON line with round trips per second and the
latency p50/p99 in microseconds.

  client_bench.py --tcp PORT [--unit 2 --address 2 --count 5 --seconds 3]
  client_bench.py --serial PATH [--baud 115200] ...
"""
import argparse
import json
import logging
import time

from pymodbus.client import ModbusSerialClient, ModbusTcpClient


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--tcp", type=int)
    p.add_argument("--serial")
    p.add_argument("--baud", type=int, default=115200)
    p.add_argument("--unit", type=int, default=2)
    p.add_argument("--address", type=int, default=2)
    p.add_argument("--count", type=int, default=5)
    p.add_argument("--seconds", type=float, default=3.0)
    a = p.parse_args()
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    if a.tcp is not None:
        client = ModbusTcpClient("127.0.0.1", port=a.tcp, timeout=2)
    else:
        # pyserial cannot set parity on a pty; the line emulator times the wire anyway.
        client = ModbusSerialClient(a.serial, baudrate=a.baud, parity="N", stopbits=1, bytesize=8, timeout=2)
    if not client.connect():
        raise SystemExit("pymodbus client: cannot connect")
    lat = []
    errors = 0
    t_end = time.perf_counter() + a.seconds
    t0 = time.perf_counter()
    while True:
        t = time.perf_counter()
        if t >= t_end:
            break
        r = client.read_input_registers(a.address, count=a.count, device_id=a.unit)
        if r.isError() or len(r.registers) != a.count:
            errors += 1
        lat.append(time.perf_counter() - t)
    elapsed = time.perf_counter() - t0
    client.close()
    lat.sort()
    pick = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] * 1e6
    print(json.dumps({
        "round_trips": len(lat),
        "errors": errors,
        "rate_per_s": len(lat) / elapsed,
        "p50_us": pick(0.50),
        "p99_us": pick(0.99),
    }), flush=True)


if __name__ == "__main__":
    main()
