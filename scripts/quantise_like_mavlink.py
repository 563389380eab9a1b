#!/usr/bin/env python3
"""Writes a copy of an orthonav MCAP log with its sensor messages quantised as the MAVLink
messages the test autopilot (tests/peers/autopilot.py) streams them quantise them, so that
`orthonav drift` on the copy says what each quantum costs against `orthonav drift` on the log.

Each part is chosen on its own:
  --imu raw        RAW_IMU as ArduPilot's GCS_MAVLINK::send_raw_imu fills it: mG and mrad/s in int16,
                   the float truncated towards zero, saturated; read back times 1e-3 (and g0)
  --imu raw-round  the same, rounded to the nearest quantum instead of truncated
  --imu highres    HIGHRES_IMU: float32 SI values
  --stamps         IMU and GPS stamps in whole µs (time_usec), baro stamps in whole ms (time_boot_ms)
  --baro           SCALED_PRESSURE: the pressure altitude as float32 hPa through the standard atmosphere
  --gps            GPS_RAW_INT and GLOBAL_POSITION_INT: 1e-7°, mm, accuracies in whole mm, velocity
                   from ground speed (cm/s) and course (0.01°) and the climb rate (cm/s)
Everything else (metadata, other topics) is copied as it is.
"""

import argparse
import json
import math
import struct
import sys

from mcap.reader import make_reader
from mcap.writer import Writer

G0 = 9.80665


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def int16_trunc(x):
    return max(-32768, min(32767, int(x)))


def int16_round(x):
    return max(-32768, min(32767, int(round(x))))


def pressure_hpa(alt_m):
    return 1013.25 * (1.0 - alt_m / 44330.77) ** (1.0 / 0.190263)


def pressure_altitude_m(p_hpa):
    return 44330.77 * (1.0 - (p_hpa / 1013.25) ** 0.190263)


def stamp(ns, unit_ns):
    return int(round(ns / unit_ns)) * unit_ns


def imu(d, mode):
    g, a = d["gyro_rad_s"], d["accel_m_s2"]
    if mode == "highres":
        d["gyro_rad_s"] = [f32(x) for x in g]
        d["accel_m_s2"] = [f32(x) for x in a]
    elif mode in ("raw", "raw-round"):
        q = int16_trunc if mode == "raw" else int16_round
        d["gyro_rad_s"] = [q(x * 1000.0) * 1e-3 for x in g]
        d["accel_m_s2"] = [q(x / G0 * 1000.0) * 1e-3 * G0 for x in a]
    return d


def gps(d):
    d["latitude"] = round(d["latitude"] * 1e7) * 1e-7
    d["longitude"] = round(d["longitude"] * 1e7) * 1e-7
    d["altitude"] = round(d["altitude"] * 1000) * 1e-3
    cov = d.get("position_covariance") or [0.0] * 9
    sh = int(math.sqrt(max(cov[0], 0.0)) * 1000) * 1e-3
    sv = int(math.sqrt(max(cov[8], 0.0)) * 1000) * 1e-3
    d["position_covariance"] = [sh * sh, 0, 0, 0, sh * sh, 0, 0, 0, sv * sv]
    v = d.get("vel_ned_m_s") or [0.0, 0.0, 0.0]
    speed = round(math.hypot(v[0], v[1]) * 100) * 1e-2
    cog = math.radians((round(math.degrees(math.atan2(v[1], v[0])) % 360 * 100) % 36000) * 1e-2)
    d["vel_ned_m_s"] = [speed * math.cos(cog), speed * math.sin(cog), round(v[2] * 100) * 1e-2]
    return d


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log")
    p.add_argument("out")
    p.add_argument("--imu", choices=["none", "raw", "raw-round", "highres"], default="none")
    p.add_argument("--stamps", action="store_true")
    p.add_argument("--baro", action="store_true")
    p.add_argument("--gps", action="store_true")
    a = p.parse_args()
    counts = {}
    with open(a.log, "rb") as f, open(a.out, "wb") as o:
        reader = make_reader(f)
        w = Writer(o)
        w.start(profile="", library="orthonav quantise_like_mavlink")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        schemas, channels = {}, {}
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), dict(channel.metadata))
            t, data = msg.log_time, msg.data
            topic = channel.topic
            if topic in ("/imu", "/baro", "/gps"):
                d = json.loads(data)
                if topic == "/imu":
                    d = imu(d, a.imu)
                    if a.stamps:
                        t = stamp(t, 1000)
                elif topic == "/baro":
                    if a.baro:
                        d["pressure_alt_m"] = pressure_altitude_m(f32(pressure_hpa(d["pressure_alt_m"])))
                    if a.stamps:
                        t = stamp(t, 1_000_000)
                else:
                    if a.gps:
                        d = gps(d)
                    if a.stamps:
                        t = stamp(t, 1000)
                d["timestamp"] = {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}
                data = json.dumps(d).encode()
                counts[topic] = counts.get(topic, 0) + 1
            w.add_message(channels[channel.id], log_time=t, data=data, publish_time=t)
        w.finish()
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
