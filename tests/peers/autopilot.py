#!/usr/bin/env python3
"""A test autopilot for `orthonav live`: plays an orthonav MCAP log (a simulated flight, or a real
log imported by `orthonav import`) over MAVLink at the log's own rate, as an autopilot streams it
(HIGHRES_IMU, RAW_IMU or SCALED_IMU, SCALED_PRESSURE, GPS_RAW_INT until the denial, HEARTBEAT,
SYSTEM_TIME), writes the log's camera frames into the camera directory at their exposure times
(written under a temporary name, then renamed), and decodes what orthonav sends back with pymavlink
(its own parser and CRC check). Its clock is the log's: boot time is log time. It answers TIMESYNC
requests as ArduPilot and PX4 do (tc1 = its clock at the request's arrival, ts1 mirrored; this
pymavlink's TIMESYNC has no target fields, as ArduPilot sends none) and sends its own every second, from whose answers it computes the offset
of orthonav's clock from its own (PX4's formula). At the end it writes a JSON summary: what was
received, the fields the autopilots read, the reset counter, the timesync offset, and the
horizontal error of the received positions against the log's truth after the denial.

Faults, each optional: --corrupt-every N (flip a payload byte of every Nth frame, so its CRC
fails), --unknown-every N (a frame of a message id no dialect knows), --swap-every N (send two
consecutive IMU messages in reverse order), --drop-link START,LEN (send nothing for LEN s),
--imu-rate-change-at S (IMU at half rate from S), --camera-stall START,LEN (no frames then),
--gps-jump START,LEN,M (GPS positions M metres north for LEN s). Times are from the log's start.

Camera: --camera-trigger sends, at each frame's exposure, what the autopilot sends when it triggers
the camera: ArduPilot's CAMERA_FEEDBACK (img_idx from 1, time_usec in UNIX time from its GPS clock,
as AP_Camera does without a feedback pin), PX4's CAMERA_TRIGGER (seq from 0, boot time).
--frame-names says how the frames are named: time (the exposure in boot µs, the default), seq (the
trigger's number, IMG_0001.png), plain (nothing in the name: letters only). --frame-delay S writes
each frame S seconds of log time after its exposure, as a camera application does after readout
and encoding. --wait-link S plays nothing until orthonav answers a HEARTBEAT, so that two runs of
one clip receive the same messages.
"""

import argparse
import base64
import bisect
import json
import math
import os
import statistics
import struct
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from mcap.reader import make_reader  # noqa: E402
from pymavlink import mavutil  # noqa: E402

R_EARTH_M = 6378137.0
UNIX_AT_BOOT_S = 1767225600  # the simulated autopilot booted at 2026-01-01T00:00:00Z


def pressure_hpa(pressure_alt_m):
    """Static pressure of the standard atmosphere at a pressure altitude (the inverse of orthonav's)."""
    return 1013.25 * (1.0 - pressure_alt_m / 44330.77) ** (1.0 / 0.190263)


def write_calibration(camera_dir, calib):
    """calibration.json, written under another name and renamed into place."""
    tmp = os.path.join(camera_dir, ".calibration.json")
    with open(tmp, "w") as f:
        json.dump(calib, f)
    os.rename(tmp, os.path.join(camera_dir, "calibration.json"))


def load(log, duration_s, camera_dir):
    """The log's messages; `duration_s` counts from its first stamp (0 on a simulated log, the
    autopilot's boot time of its first record on an imported one). The calibration is written
    into the camera directory as soon as it is read (the log's first record), so that orthonav,
    waiting for it, does not wait for the whole log to be read."""
    msgs, truth, calib, origin = [], [], None, None
    t_first = None
    with open(log, "rb") as f:
        for _schema, channel, m in make_reader(f).iter_messages(log_time_order=True):
            t = m.log_time * 1e-9
            if t_first is None:
                t_first = t
            if duration_s is not None and t > t_first + duration_s:
                continue
            d = json.loads(m.data)
            topic = channel.topic
            if topic == "/truth/pose":
                truth.append((t, d["lat_deg"], d["lon_deg"]))
            elif topic == "/camera/calibration":
                k = d["K"]
                calib = {
                    "width": d["width"], "height": d["height"],
                    "fx": k[0], "fy": k[4], "cx": k[2], "cy": k[5],
                    "distortion": d.get("D", []),
                    "mount_body_from_camera": d.get("mount_body_from_camera", [1, 0, 0, 0]),
                    "vignetting": d.get("vignetting", 0.0), "gamma": d.get("gamma", 1.0),
                }
                if camera_dir:
                    os.makedirs(camera_dir, exist_ok=True)
                    write_calibration(camera_dir, calib)
            elif topic == "/origin":
                origin = d
            elif topic in ("/imu", "/baro", "/gps", "/camera/image"):
                msgs.append((m.log_time, topic, d))
    return msgs, truth, calib, origin, t_first or 0.0


class Receiver(threading.Thread):
    """Decodes everything orthonav sends (pymavlink checks every CRC), and answers its TIMESYNC
    requests."""

    def __init__(self, conn, clock_ns, send_answer):
        super().__init__(daemon=True)
        self.conn = conn
        self.clock_ns = clock_ns
        self.send_answer = send_answer
        self.stop = False
        self.counts = {}
        self.bad = 0
        self.positions = []
        self.fields_bad = []
        self.status = []
        self.resets = []
        self.timesync_pending = set()
        self.timesync_offsets_ns = []
        self.timesync_rtts_ns = []
        self.timesync_answered = 0

    def run(self):
        while not self.stop:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            now_ns = self.clock_ns()
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.bad += 1
                continue
            self.counts[kind] = self.counts.get(kind, 0) + 1
            if kind == "TIMESYNC":
                if m.tc1 == 0:
                    # As ArduPilot's handle_timesync and PX4's Timesync: our clock at the
                    # request's arrival, ts1 mirrored.
                    self.send_answer(now_ns, m.ts1)
                    self.timesync_answered += 1
                elif m.ts1 in self.timesync_pending:
                    self.timesync_pending.discard(m.ts1)
                    # PX4: offset = (ts1 + now - 2 tc1) / 2, this clock minus orthonav's.
                    self.timesync_offsets_ns.append((m.ts1 + now_ns - 2 * m.tc1) / 2)
                    self.timesync_rtts_ns.append(now_ns - m.ts1)
            elif kind == "GPS_INPUT":
                ok = (m.ignore_flags == 0 and m.fix_type >= 3 and m.satellites_visible >= 6
                      and m.horiz_accuracy > 0 and m.vert_accuracy > 0 and m.speed_accuracy > 0
                      and all(math.isfinite(v) for v in (m.alt, m.vn, m.ve, m.vd, m.hdop, m.vdop))
                      and m.time_week > 0)
                if not ok and len(self.fields_bad) < 5:
                    self.fields_bad.append(str(m))
                self.positions.append((m.time_usec * 1e-6, m.lat * 1e-7, m.lon * 1e-7, ok))
            elif kind == "ODOMETRY":
                ok = (m.frame_id == 1 and m.child_frame_id == 1 and m.estimator_type == 2
                      and m.pose_covariance[0] > 0 and m.pose_covariance[6] > 0
                      and m.pose_covariance[11] > 0 and all(math.isfinite(v) for v in (m.x, m.y, m.z)))
                if not ok and len(self.fields_bad) < 5:
                    self.fields_bad.append(str(m))
                self.positions.append((m.time_usec * 1e-6, m.x, m.y, ok))
                self.resets.append(m.reset_counter)
            elif kind == "VISION_POSITION_ESTIMATE":
                ok = m.covariance[0] > 0 and m.covariance[6] > 0
                self.positions.append((m.usec * 1e-6, m.x, m.y, ok))
                self.resets.append(m.reset_counter)
            elif kind == "STATUSTEXT":
                self.status.append(m.text)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--log", required=True)
    p.add_argument("--connect", default="udpout:127.0.0.1:14550")
    p.add_argument("--camera-dir", help="where frames go (a log without frames needs none)")
    p.add_argument("--duration", type=float)
    p.add_argument("--deny-at", type=float, help="stop GPS_RAW_INT from this log time (s)")
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--imu", choices=["highres", "raw", "scaled"], default="highres",
                   help="HIGHRES_IMU (PX4), RAW_IMU or SCALED_IMU (ArduPilot: mG, mrad/s)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot")
    p.add_argument("--drain", type=float, default=2.0, help="keep listening this long after the end (s)")
    p.add_argument("--summary", required=True)
    p.add_argument("--corrupt-every", type=int)
    p.add_argument("--unknown-every", type=int)
    p.add_argument("--swap-every", type=int)
    p.add_argument("--drop-link")
    p.add_argument("--imu-rate-change-at", type=float)
    p.add_argument("--camera-stall")
    p.add_argument("--gps-jump")
    p.add_argument("--camera-trigger", action="store_true",
                   help="send CAMERA_FEEDBACK (ardupilot) or CAMERA_TRIGGER (px4) at each exposure")
    p.add_argument("--frame-names", choices=["time", "seq", "plain"], default="time")
    p.add_argument("--frame-delay", type=float, default=0.0,
                   help="write each frame this long (s of log time) after its exposure")
    p.add_argument("--wait-link", type=float, metavar="S",
                   help="before playing, send HEARTBEAT until orthonav answers (at most S s), so "
                        "that no message of the log is sent before it listens")
    a = p.parse_args()

    msgs, truth, calib, origin, t_first = load(a.log, a.duration, a.camera_dir)
    if a.camera_dir:
        os.makedirs(a.camera_dir, exist_ok=True)

    conn = mavutil.mavlink_connection(a.connect, source_system=1, source_component=1, dialect="ardupilotmega")
    conn.mav.robust_parsing = True
    mav = conn.mav
    send_lock = threading.Lock()
    start = time.monotonic()

    def clock_ns():
        """The autopilot's boot time: the log's time."""
        return int(round((t_first + (time.monotonic() - start) * a.speed) * 1e9))

    def answer_timesync(tc1, ts1):
        send(mav.timesync_encode(tc1, ts1), clock_ns() * 1e-9)

    rx = Receiver(conn, clock_ns, answer_timesync)
    ap = (mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if a.autopilot == "ardupilot"
          else mavutil.mavlink.MAV_AUTOPILOT_PX4)
    drop = tuple(float(x) for x in a.drop_link.split(",")) if a.drop_link else None
    stall = tuple(float(x) for x in a.camera_stall.split(",")) if a.camera_stall else None
    jump = tuple(float(x) for x in a.gps_jump.split(",")) if a.gps_jump else None
    sent = {"frames": 0, "corrupted": 0, "unknown": 0, "swapped": 0, "dropped": 0, "triggers": 0}
    frames_sent = [0]

    def send(msg, t):
        with send_lock:
            send_locked(msg, t - t_first)

    def send_locked(msg, t):
        if drop and drop[0] <= t < drop[0] + drop[1]:
            sent["dropped"] += 1
            return
        buf = bytearray(msg.pack(mav))
        frames_sent[0] += 1
        if a.corrupt_every and frames_sent[0] % a.corrupt_every == 0:
            buf[12] ^= 0x5A  # a payload byte: the CRC no longer matches
            sent["corrupted"] += 1
        conn.write(bytes(buf))
        mav.seq = (mav.seq + 1) % 256
        if a.unknown_every and frames_sent[0] % a.unknown_every == 0:
            # A MAVLink 2 frame with message id 0xFFFFF0 (no dialect has it), CRC extra 0.
            payload = b"\x01\x02\x03"
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, mav.seq, 1, 1, 0xFFF0, 0xFF)
            crc = mavutil.mavlink.x25crc(hdr[1:] + payload + b"\x00").crc
            conn.write(hdr + payload + struct.pack("<H", crc))
            mav.seq = (mav.seq + 1) % 256
            sent["unknown"] += 1

    def frame_name(n, t_us, ext):
        if a.frame_names == "time":
            return f"frame_{t_us:012d}.{ext}"
        if a.frame_names == "seq":
            return f"IMG_{n:04d}.{ext}"
        letters = ""
        while True:
            n, r = divmod(n, 26)
            letters = chr(ord("a") + r) + letters
            if n == 0:
                break
        return f"img_{letters}.{ext}"

    def write_frame(name, data):
        path = os.path.join(a.camera_dir, name)
        with open(path + ".tmp", "wb") as f:
            f.write(data)
        os.rename(path + ".tmp", path)
        sent["frames"] += 1

    if a.wait_link:
        # orthonav on udpin learns where to send from the first datagram; its HEARTBEAT (within a
        # second) says it listens. Nothing of the log is sent before.
        waited = time.monotonic()
        while time.monotonic() - waited < a.wait_link:
            with send_lock:
                conn.write(mav.heartbeat_encode(mavutil.mavlink.MAV_TYPE_FIXED_WING, ap, 0, 0,
                                                mavutil.mavlink.MAV_STATE_STANDBY).pack(mav))
                mav.seq = (mav.seq + 1) % 256
            if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1) is not None:
                break
        else:
            print(f"no answer from orthonav within {a.wait_link} s", file=sys.stderr)
            return 2
    start = time.monotonic()
    rx.start()
    next_heartbeat = 0.0
    held = None
    imu_n = 0
    frame_n = 0
    delayed = []  # (log time to write at, name, bytes)
    for log_ns, topic, d in msgs:
        t = log_ns * 1e-9
        rel = t - t_first
        due = start + rel / a.speed
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        while delayed and delayed[0][0] <= t:
            _, name, data = delayed.pop(0)
            write_frame(name, data)
        if t >= next_heartbeat:
            next_heartbeat = t + 1.0
            send(mav.heartbeat_encode(mavutil.mavlink.MAV_TYPE_FIXED_WING, ap, 0, 0, mavutil.mavlink.MAV_STATE_ACTIVE), t)
            # One instant in both clocks: boot ms and the UNIX µs of that same ms.
            boot_ms = int(round(t * 1000))
            send(mav.system_time_encode(UNIX_AT_BOOT_S * 1_000_000 + boot_ms * 1000, boot_ms), t)
            ts1 = clock_ns()
            rx.timesync_pending.add(ts1)
            send(mav.timesync_encode(0, ts1), t)
        t_us = int(round(log_ns / 1000))
        if topic == "/imu":
            imu_n += 1
            if a.imu_rate_change_at is not None and rel >= a.imu_rate_change_at and imu_n % 2 == 0:
                continue
            g, f = d["gyro_rad_s"], d["accel_m_s2"]
            if a.imu == "highres":
                msg = mav.highres_imu_encode(t_us, f[0], f[1], f[2], g[0], g[1], g[2], 0, 0, 0, 0, 0, 0, 20.0, 0x3F)
            else:
                # ArduPilot's scalings (GCS_MAVLINK::send_raw_imu / send_scaled_imu): mG, mrad/s,
                # the float passed to an int16_t parameter, so truncated towards zero; a sample
                # beyond the field (a real log's spike) saturates, as ARM's conversion does.
                mg = [max(-32768, min(32767, int(x / 9.80665 * 1000))) for x in f]
                mr = [max(-32768, min(32767, int(x * 1000))) for x in g]
                if a.imu == "raw":
                    msg = mav.raw_imu_encode(t_us, mg[0], mg[1], mg[2], mr[0], mr[1], mr[2], 0, 0, 0)
                else:
                    msg = mav.scaled_imu_encode(int(round(log_ns / 1e6)), mg[0], mg[1], mg[2],
                                                mr[0], mr[1], mr[2], 0, 0, 0)
            if a.swap_every and imu_n % a.swap_every == 0 and held is None:
                held = (msg, t)
                sent["swapped"] += 1
                continue
            send(msg, t)
            if held is not None:
                send(*held)
                held = None
        elif topic == "/baro":
            send(mav.scaled_pressure_encode(int(round(log_ns / 1e6)), pressure_hpa(d["pressure_alt_m"]), 0.0, 2000), t)
        elif topic == "/gps":
            if a.deny_at is not None and rel >= a.deny_at:
                continue
            lat_deg = d["latitude"]
            if jump and jump[0] <= rel < jump[0] + jump[1]:
                lat_deg += math.degrees(jump[2] / R_EARTH_M)
                sent["gps_jumped"] = sent.get("gps_jumped", 0) + 1
            cov = d.get("position_covariance") or [0] * 9
            sh, sv = math.sqrt(max(cov[0], 0)), math.sqrt(max(cov[8], 0))
            v = d.get("vel_ned_m_s") or [0, 0, 0]
            speed = math.hypot(v[0], v[1])
            cog = int(round(math.degrees(math.atan2(v[1], v[0])) % 360 * 100)) % 36000
            alt_mm = int(round(d["altitude"] * 1000))
            # The autopilot's own estimate, streamed beside it (its climb rate: GPS_RAW_INT has none).
            send(mav.global_position_int_encode(int(round(log_ns / 1e6)), int(round(lat_deg * 1e7)),
                                                int(round(d["longitude"] * 1e7)), alt_mm, 0,
                                                int(round(v[0] * 100)), int(round(v[1] * 100)),
                                                int(round(v[2] * 100)), cog), t)
            send(mav.gps_raw_int_encode(t_us, 3, int(round(lat_deg * 1e7)), int(round(d["longitude"] * 1e7)),
                                        alt_mm, int(sh * 100), int(sv * 100), int(round(speed * 100)), cog, 12,
                                        alt_mm, int(sh * 1000), int(sv * 1000), 100, 0, 0), t)
        elif topic == "/camera/image":
            # The autopilot triggers the camera; its image number (ArduPilot's from 1, PX4's from 0).
            n = frame_n + 1 if a.autopilot == "ardupilot" else frame_n
            frame_n += 1
            if a.camera_trigger:
                if a.autopilot == "ardupilot":
                    send(mav.camera_feedback_encode(UNIX_AT_BOOT_S * 1_000_000 + t_us, 0, 0, n & 0xFFFF,
                                                    0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0), t)
                else:
                    send(mav.camera_trigger_encode(t_us, n), t)
                sent["triggers"] += 1
            if not a.camera_dir or (stall and stall[0] <= rel < stall[0] + stall[1]):
                continue
            ext = "png" if d.get("format") == "png" else "jpg"
            name, data = frame_name(n, t_us, ext), base64.b64decode(d["data"])
            if a.frame_delay > 0:
                delayed.append((t + a.frame_delay, name, data))
            else:
                write_frame(name, data)
    for _, name, data in delayed:
        write_frame(name, data)
    time.sleep(a.drain)
    rx.stop = True
    rx.join(1.0)

    # Horizontal error of the received positions against the truth, after the denial.
    tt = [x[0] for x in truth]
    deny = t_first + (a.deny_at if a.deny_at is not None else 0.0)
    sq, n, worst = 0.0, 0, 0.0
    lat0 = origin["lat_deg"] if origin else (truth[0][1] if truth else 0.0)
    lon0 = origin["lon_deg"] if origin else (truth[0][2] if truth else 0.0)
    for t, x, y, _ok in rx.positions:
        if t < deny or not tt or t > tt[-1]:
            continue
        i = bisect.bisect_left(tt, t)
        i0, i1 = max(i - 1, 0), min(i, len(tt) - 1)
        w = 0.0 if tt[i1] == tt[i0] else (t - tt[i0]) / (tt[i1] - tt[i0])
        lat = truth[i0][1] + w * (truth[i1][1] - truth[i0][1])
        lon = truth[i0][2] + w * (truth[i1][2] - truth[i0][2])
        if a.autopilot == "ardupilot":
            dn = math.radians(x - lat) * R_EARTH_M
            de = math.radians(y - lon) * R_EARTH_M * math.cos(math.radians(lat))
        else:
            # Local NED about the log's origin.
            tn = math.radians(lat - lat0) * R_EARTH_M
            te = math.radians(lon - lon0) * R_EARTH_M * math.cos(math.radians(lat0))
            dn, de = x - tn, y - te
        e2 = dn * dn + de * de
        sq += e2
        n += 1
        worst = max(worst, math.sqrt(e2))
    summary = {
        "log": a.log,
        "sent": {"messages": frames_sent[0], **sent},
        "received": rx.counts,
        "crc_errors": rx.bad,
        "positions": len(rx.positions),
        "positions_fields_ok": sum(1 for p in rx.positions if p[3]),
        "fields_bad_examples": rx.fields_bad,
        "status_texts": rx.status,
        "denied_at_s": a.deny_at,
        "after_denial": n,
        "horizontal_rms_m": math.sqrt(sq / n) if n else None,
        "horizontal_max_m": worst if n else None,
        "reset_counter_max": max(rx.resets) if rx.resets else None,
        "reset_counter_changes": sum(1 for x, y in zip(rx.resets, rx.resets[1:]) if x != y),
        "timesync": {
            "requests_answered": rx.timesync_answered,
            "answers": len(rx.timesync_offsets_ns),
            "offset_ms_median": (statistics.median(rx.timesync_offsets_ns) * 1e-6
                                 if rx.timesync_offsets_ns else None),
            "rtt_ms_median": (statistics.median(rx.timesync_rtts_ns) * 1e-6
                              if rx.timesync_rtts_ns else None),
        },
    }
    with open(a.summary, "w") as f:
        json.dump(summary, f, indent=2)
    print(json.dumps({k: summary[k] for k in ("received", "crc_errors", "positions", "horizontal_rms_m")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
