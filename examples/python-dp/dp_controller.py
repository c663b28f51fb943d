#!/usr/bin/python3
"""Independent dynamic-positioning controller for the dp-hil triangular pump-jet platform.

Standard library only.  Reads NMEA 0183 (GGA / RMC / HDT) from the position link, estimates
pose and velocity with a per-axis Kalman filter (position, velocity, slowly varying force
bias; the input is the jets' force as the drives report it back in TRD), runs a PD + integral
law in the earth frame (surge/sway) and in yaw, allocates the demand to the three azimuthing
jets (minimum-norm pseudo-inverse, idle floor lifted through the null space, saturation
scaling, thrust reduced while a jet is still turning) and writes IEC 61162-1 TRC demands on
the jets link, one set of three per fix received.

Run it under the rig:

    hil run --jets-format trc --controller-cmd \
        'python3 dp_controller.py --position {position} --jets {jets}'

Everything else comes from the rig's DP_HIL_* environment (target, site, fix rate, jet limits,
clock) and, when present, from the TOML files it names ({config}, {scenario}).
"""

import argparse
import csv
import math
import os
import select
import signal
import socket
import sys
import time

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover - older Pythons: defaults only
    tomllib = None

import termios
import tty

# --------------------------------------------------------------------------------------------
# Platform data (README "What your controller controls"; mass and geometry from the rig's
# TOML if available, else these defaults).
# --------------------------------------------------------------------------------------------

JETS_XY = [(27.64, 0.0), (-13.82, 17.50), (-13.82, -17.50)]  # body frame, x fwd, y port
JET_MAX_N = 20000.0
JET_MIN_RPM = 400.0
JET_MAX_RPM = 1600.0
AZ_RATE_DPS = math.degrees(0.84)

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def log(msg):
    try:
        sys.stderr.write("dp_controller: %s\n" % msg)
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


_LOG_COUNTS = {}


def log_limited(kind, msg):
    """Log the first 5 messages of a kind, then every 100th (no log flood from bad input)."""
    n = _LOG_COUNTS.get(kind, 0) + 1
    _LOG_COUNTS[kind] = n
    if n <= 5 or n % 100 == 0:
        log(msg + ("" if n <= 5 else " (%d times)" % n))


def env_float(name, default):
    try:
        v = float(os.environ.get(name, ""))
        return v if math.isfinite(v) else default
    except ValueError:
        return default


def wrap_pi(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def wrap_180(a):
    return (a + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------------------------
# NMEA
# --------------------------------------------------------------------------------------------

def nmea_checksum_ok(line):
    """Return the sentence body (between '$' and '*') if the checksum is right, else None."""
    i = line.rfind("$")
    if i < 0:
        return None
    line = line[i:]
    star = line.rfind("*")
    if star < 0 or len(line) < star + 3 or len(line) > 110:
        return None
    body = line[1:star]
    try:
        want = int(line[star + 1:star + 3], 16)
    except ValueError:
        return None
    got = 0
    for ch in body:
        got ^= ord(ch)
    if got != want:
        return None
    return body


def nmea_sentence(body):
    """'$' + body + '*' + checksum + CRLF."""
    cs = 0
    for ch in body:
        cs ^= ord(ch)
    return "$%s*%02X\r\n" % (body, cs)


def parse_time(s):
    """hhmmss[.ss] -> seconds of day, or None."""
    if len(s) < 6:
        return None
    try:
        h = int(s[0:2])
        m = int(s[2:4])
        sec = float(s[4:])
    except ValueError:
        return None
    if h > 23 or m > 59 or not (0.0 <= sec < 61.0):
        return None
    return h * 3600.0 + m * 60.0 + sec


def parse_latlon(v, hemi, deg_digits):
    if len(v) < deg_digits + 2:
        return None
    try:
        d = int(v[:deg_digits])
        m = float(v[deg_digits:])
    except ValueError:
        return None
    if not (0.0 <= m < 60.0) or not math.isfinite(m):
        return None
    val = d + m / 60.0
    if hemi in ("S", "W"):
        val = -val
    elif hemi not in ("N", "E"):
        return None
    lim = 90.0 if deg_digits == 2 else 180.0
    if val > lim or val < -lim:
        return None
    return val


# --------------------------------------------------------------------------------------------
# Links
# --------------------------------------------------------------------------------------------

def parse_address(addr):
    """'scheme://rest?k=v&k=v' -> (scheme, rest, {k: v})."""
    if "://" not in addr:
        raise ValueError("not a link address: %r" % addr)
    scheme, rest = addr.split("://", 1)
    query = {}
    if "?" in rest:
        rest, q = rest.split("?", 1)
        for kv in q.split("&"):
            if not kv:
                continue
            k, _, v = kv.partition("=")
            query[k] = v
    return scheme, rest, query


def split_hostport(hp):
    if hp.startswith("["):
        host, _, port = hp[1:].partition("]:")
    else:
        host, _, port = hp.rpartition(":")
    return host, int(port)


BAUDS = {4800: termios.B4800, 9600: termios.B9600, 19200: termios.B19200,
         38400: termios.B38400, 57600: termios.B57600, 115200: termios.B115200}


class InputLink:
    """A receiving link: udp:// (with ?from=) or serial:// (a tty / pty, raw mode)."""

    def __init__(self, addr):
        self.addr = addr
        self.scheme, rest, q = parse_address(addr)
        self.sock = None
        self.fd = None
        self.from_addr = None
        self.buf = b""
        self.foreign = 0
        if self.scheme == "udp":
            host, port = split_hostport(rest)
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
            self.sock.setblocking(False)
            if "from" in q:
                fh, fp = split_hostport(q["from"])
                self.from_addr = (socket.gethostbyname(fh), fp)
            self.datagram = True
        elif self.scheme == "serial":
            path = rest
            self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            try:
                tty.setraw(self.fd)
                baud = int(q.get("baud", "9600"))
                attrs = termios.tcgetattr(self.fd)
                if baud in BAUDS:
                    attrs[4] = attrs[5] = BAUDS[baud]
                attrs[2] |= termios.CLOCAL | termios.CREAD
                termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
            except (termios.error, ValueError) as e:
                log("warning: could not set %s raw: %s" % (path, e))
            self.datagram = False
        else:
            raise ValueError("unsupported input link %r (udp:// or serial://)" % addr)

    def fileno(self):
        return self.sock.fileno() if self.sock is not None else self.fd

    def read_chunks(self):
        """Return a list of chunks; each chunk is a list of text lines (a datagram is one chunk,
        a stream read gives one chunk of its complete lines)."""
        out = []
        if self.sock is not None:
            while True:
                try:
                    data, src = self.sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                if self.from_addr is not None and src != self.from_addr:
                    self.foreign += 1
                    continue
                out.append(split_lines(data))
        else:
            data = b""
            while True:
                try:
                    d = os.read(self.fd, 65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                if not d:
                    break
                data += d
                if len(data) > 1 << 20:
                    break
            if data:
                self.buf += data
                if b"\n" in self.buf or b"\r" in self.buf:
                    cut = max(self.buf.rfind(b"\n"), self.buf.rfind(b"\r"))
                    complete, self.buf = self.buf[:cut + 1], self.buf[cut + 1:]
                    out.append(split_lines(complete))
                if len(self.buf) > 4096:  # a line that never ends: drop it
                    self.buf = b""
        return out


def split_lines(data):
    text = data.decode("ascii", errors="replace")
    return [ln.strip() for ln in text.replace("\r", "\n").split("\n") if ln.strip()]


class JetsLink:
    """udp://HOST:PORT?bind=IP:PORT (send TRC, read TRD back on the same socket) or serial://."""

    def __init__(self, addr):
        self.scheme, rest, q = parse_address(addr)
        self.sock = None
        self.fd = None
        self.buf = b""
        if self.scheme == "udp":
            host, port = split_hostport(rest)
            self.dest = (socket.gethostbyname(host), port)
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if "bind" in q:
                bh, bp = split_hostport(q["bind"])
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((bh, bp))
            self.sock.setblocking(False)
        elif self.scheme == "serial":
            self.fd = os.open(rest, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            try:
                tty.setraw(self.fd)
            except termios.error:
                pass
        else:
            raise ValueError("unsupported jets link %r (udp:// or serial://)" % addr)

    def fileno(self):
        return self.sock.fileno() if self.sock is not None else self.fd

    def send(self, text):
        data = text.encode("ascii")
        try:
            if self.sock is not None:
                self.sock.sendto(data, self.dest)
            else:
                os.write(self.fd, data)
            return True
        except OSError:  # ECONNREFUSED from a peer not yet / no longer there, EAGAIN
            return False

    def read_lines(self):
        lines = []
        while True:
            try:
                if self.sock is not None:
                    data = self.sock.recv(65536)
                else:
                    data = os.read(self.fd, 65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not data:
                break
            if self.sock is not None:
                lines.extend(split_lines(data))
            else:
                self.buf += data
        if self.fd is not None and self.buf:
            cut = max(self.buf.rfind(b"\n"), self.buf.rfind(b"\r"))
            if cut >= 0:
                lines.extend(split_lines(self.buf[:cut + 1]))
                self.buf = self.buf[cut + 1:]
            if len(self.buf) > 4096:
                self.buf = b""
        return lines


# --------------------------------------------------------------------------------------------
# Estimation: per-axis Kalman filter, state (position, velocity, bias acceleration)
# --------------------------------------------------------------------------------------------

class AxisKF:
    def __init__(self, r_meas, q_acc, q_bias, angle=False):
        self.r = r_meas          # measurement variance
        self.qa = q_acc          # white acceleration spectral density
        self.qb = q_bias         # bias (acceleration) random-walk spectral density
        self.angle = angle
        self.x = None            # [p, v, b]
        self.P = None

    def reset(self, p, v=0.0):
        self.x = [p, v, 0.0]
        self.P = [[self.r, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1e-4]]

    def predict(self, dt, acc):
        """acc: known acceleration input (force / mass) over the interval."""
        if self.x is None or dt <= 0.0:
            return
        p, v, b = self.x
        a = acc + b
        p = p + v * dt + 0.5 * a * dt * dt
        v = v + a * dt
        if self.angle:
            p = wrap_pi(p)
        self.x = [p, v, b]
        # P = F P F' + Q, F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]
        F = [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]]
        P = self.P
        FP = [[sum(F[i][k] * P[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        Pn = [[sum(FP[i][k] * F[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        qa, qb = self.qa, self.qb
        Pn[0][0] += qa * dt ** 3 / 3.0
        Pn[0][1] += qa * dt ** 2 / 2.0
        Pn[1][0] += qa * dt ** 2 / 2.0
        Pn[1][1] += qa * dt
        Pn[2][2] += qb * dt
        self.P = Pn

    def innovation(self, z):
        y = z - self.x[0]
        if self.angle:
            y = wrap_pi(y)
        return y, self.P[0][0] + self.r

    def update(self, z):
        y, s = self.innovation(z)
        P = self.P
        K = [P[0][0] / s, P[1][0] / s, P[2][0] / s]
        self.x = [self.x[i] + K[i] * y for i in range(3)]
        if self.angle:
            self.x[0] = wrap_pi(self.x[0])
        row0 = P[0][:]
        self.P = [[P[i][j] - K[i] * row0[j] for j in range(3)] for i in range(3)]
        # keep symmetric
        for i in range(3):
            for j in range(i + 1, 3):
                m = 0.5 * (self.P[i][j] + self.P[j][i])
                self.P[i][j] = self.P[j][i] = m


# --------------------------------------------------------------------------------------------
# Thrust allocation
# --------------------------------------------------------------------------------------------

def mat3_inv(m):
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return [[(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
            [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
            [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det]]


class Allocator:
    """tau = (X, Y, N) in the body frame -> per-jet force vectors (fx, fy)."""

    def __init__(self, jets_xy, t_max, t_idle, fix_rate_hz):
        self.jets = jets_xy
        self.t_max = t_max
        self.t_idle = t_idle
        # J: 3 x 6, columns (fx_i, fy_i); N = x fy - y fx
        J = [[0.0] * 6 for _ in range(3)]
        for i, (x, y) in enumerate(jets_xy):
            J[0][2 * i] = 1.0
            J[1][2 * i + 1] = 1.0
            J[2][2 * i] = -y
            J[2][2 * i + 1] = x
        JJt = [[sum(J[r][k] * J[c][k] for k in range(6)) for c in range(3)] for r in range(3)]
        inv = mat3_inv(JJt)
        # J+ = J' (J J')^-1 : 6 x 3
        self.pinv = [[sum(J[k][r] * inv[k][c] for k in range(3)) for c in range(3)]
                     for r in range(6)]
        # null-space direction: every jet pushing radially outward, in proportion to its
        # distance from G (sum of r_i is 0 because G is the jets' centroid; radial: no moment)
        cx = sum(x for x, _ in jets_xy) / 3.0
        cy = sum(y for _, y in jets_xy) / 3.0
        rad = [(x - cx, y - cy) for x, y in jets_xy]
        rmin = min(math.hypot(*r) for r in rad)
        self.null = [(rx / rmin, ry / rmin) for rx, ry in rad]
        self.side = 1.0            # +1 outward lift, -1 inward
        self.other_better = 0      # fixes in a row the other side was clearly cheaper
        self.switch_after = int(round(4.0 * fix_rate_hz))

    def _lift(self, f0, sign, floor):
        """Smallest k >= 0 with |f0_i + sign k n_i| >= floor for every jet."""
        ivals = []
        for (fx, fy), (nx, ny) in zip(f0, self.null):
            nx, ny = sign * nx, sign * ny
            a = nx * nx + ny * ny
            bq = 2.0 * (fx * nx + fy * ny)
            c = fx * fx + fy * fy - floor * floor
            disc = bq * bq - 4.0 * a * c
            if disc <= 0.0:
                continue
            sq = math.sqrt(disc)
            ivals.append(((-bq - sq) / (2 * a), (-bq + sq) / (2 * a)))
        k = 0.0
        for _ in range(8):
            moved = False
            for k1, k2 in ivals:
                if k1 < k < k2 or (k == 0.0 and k1 < 0.0 < k2) or (k1 <= k < k2 and k1 >= 0):
                    k = k2
                    moved = True
            if not moved:
                break
        return k

    def allocate(self, tau):
        f = [sum(self.pinv[r][c] * tau[c] for c in range(3)) for r in range(6)]
        f0 = [(f[0], f[1]), (f[2], f[3]), (f[4], f[5])]
        floor = 1.05 * self.t_idle
        k_same = self._lift(f0, self.side, floor)
        k_other = self._lift(f0, -self.side, floor)
        cost = lambda k, s: sum(math.hypot(fx + s * k * nx, fy + s * k * ny)
                                for (fx, fy), (nx, ny) in zip(f0, self.null))
        c_same = cost(k_same, self.side)
        c_other = cost(k_other, -self.side)
        if c_other < c_same - self.t_idle:
            self.other_better += 1
        else:
            self.other_better = 0
        if self.other_better >= self.switch_after:
            self.side = -self.side
            k_same = k_other
            self.other_better = 0
        s = self.side
        forces = [(fx + s * k_same * nx, fy + s * k_same * ny)
                  for (fx, fy), (nx, ny) in zip(f0, self.null)]
        peak = max(math.hypot(fx, fy) for fx, fy in forces)
        scale = 1.0
        if peak > self.t_max:
            scale = self.t_max / peak
            forces = [(fx * scale, fy * scale) for fx, fy in forces]
        return forces, scale


# --------------------------------------------------------------------------------------------
# The controller
# --------------------------------------------------------------------------------------------

class Params:
    pass


def load_toml(path):
    if not path or tomllib is None:
        return {}
    try:
        with open(path, "rb") as fh:
            if os.fstat(fh.fileno()).st_size > 1 << 20:
                return {}
            return tomllib.load(fh)
    except (OSError, ValueError) as e:
        log("warning: could not read %s: %s" % (path, e))
        return {}


def tget(d, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def build_params(args):
    p = Params()
    cfg = load_toml(args.config or os.environ.get("DP_HIL_CONFIG"))
    scn = load_toml(args.scenario or os.environ.get("DP_HIL_SCENARIO"))

    p.site_lat = env_float("DP_HIL_SITE_LAT_DEG", tget(cfg, "site", "lat_deg", default=36.62))
    p.site_lon = env_float("DP_HIL_SITE_LON_DEG", tget(cfg, "site", "lon_deg", default=21.58))
    p.target_x = env_float("DP_HIL_TARGET_X_M", 0.0)
    p.target_y = env_float("DP_HIL_TARGET_Y_M", 0.0)
    p.target_psi = math.radians(90.0 - env_float("DP_HIL_TARGET_HEADING_DEG", 90.0))
    p.fix_rate = env_float("DP_HIL_FIX_RATE_HZ", 5.0)
    if not (0.01 <= p.fix_rate <= 100.0):
        p.fix_rate = 5.0
    p.t_max = env_float("DP_HIL_JET_MAX_THRUST_N", JET_MAX_N)
    p.rpm_min = env_float("DP_HIL_JET_MIN_RPM", JET_MIN_RPM)
    p.rpm_max = env_float("DP_HIL_JET_MAX_RPM", JET_MAX_RPM)
    p.t_idle = p.t_max * (p.rpm_min / p.rpm_max) ** 2
    p.clock = os.environ.get("DP_HIL_CLOCK", "lockstep")

    # antenna lever arm (body frame), from the config the rig's own controller gets
    p.ant_x = float(tget(cfg, "antenna", "x_m", default=tget(scn, "gps", "antenna_x_m", default=0.0)))
    p.ant_y = float(tget(cfg, "antenna", "y_m", default=tget(scn, "gps", "antenna_y_m", default=0.0)))

    # Rigid-body mass (from the rig's TOML, else the value it ships); added mass estimated from
    # the displaced volume (hydrostatic balance) and the cylinders' added-mass coefficient.
    mass = float(tget(cfg, "model", "mass_kg", default=tget(scn, "platform", "mass_kg", default=425000.0)))
    ca = float(tget(cfg, "model", "added_mass_coefficient", default=0.8))
    rho = float(tget(cfg, "model", "water_density_kgm3", default=1024.0))
    added = ca * mass  # Ca * rho * V with rho * V = mass (floating)
    p.m_eff = mass + added
    # Yaw inertia: rigid part between a plate (~12 m radius of gyration) and point masses at
    # the columns (~24 m); take ~18 m.  Added part: each column's added mass at its distance.
    r2_cols = sum(x * x + y * y for x, y in JETS_XY) / 3.0
    p.i_eff = mass * 18.0 ** 2 + added * r2_cols
    if args.inertia is not None:
        p.i_eff = args.inertia
    del rho

    p.omega = args.omega
    p.filter_bw = args.filter_bw
    w = p.omega
    # PID, triple pole at -w on the ideal double integrator: Kd = 3 m w, Kp = 3 m w^2, Ki = m w^3
    p.kp_xy, p.kd_xy, p.ki_xy = 3 * p.m_eff * w * w, 3 * p.m_eff * w, p.m_eff * w ** 3
    p.kp_psi, p.kd_psi, p.ki_psi = 3 * p.i_eff * w * w, 3 * p.i_eff * w, p.i_eff * w ** 3
    p.int_limit_n = 40000.0          # integral force limit (|Ki * integral|)
    p.int_limit_nm = 1.2e6
    p.pos_sigma = 1.42               # GPS noise (README: ~1.4 m recorded)
    p.hdg_sigma = math.radians(0.46)
    p.heading_timeout = 2.0
    p.fix_timeout = 2.0
    return p


class Controller:
    def __init__(self, p, jets, csv_path=None):
        self.p = p
        self.jets = jets
        wf = p.filter_bw if p.filter_bw else max(0.15, 5.0 * p.omega)  # estimator bandwidth
        # white-acceleration density so that the position/velocity filter has bandwidth wf
        qa_xy = (p.pos_sigma ** 2) * wf ** 4
        qa_psi = (p.hdg_sigma ** 2) * wf ** 4
        wb = 1.0 * p.omega
        qb_xy = qa_xy * (wb / wf) ** 2 * 0.1
        qb_psi = qa_psi * (wb / wf) ** 2 * 0.1
        self.kf = [AxisKF(p.pos_sigma ** 2, qa_xy, qb_xy),
                   AxisKF(p.pos_sigma ** 2, qa_xy, qb_xy),
                   AxisKF(p.hdg_sigma ** 2, qa_psi, qb_psi, angle=True)]
        self.alloc = Allocator(JETS_XY, p.t_max, p.t_idle, p.fix_rate)
        self.integ = [0.0, 0.0, 0.0]
        self.t_filter = None           # receiver time (s of day, unwrapped) of the filter state
        self.t_last_fix = None
        self.day_offset = 0.0
        self.last_raw_t = None
        self.pending_heading = None    # HDT (radians, paper psi) since the last fix
        self.last_heading_t = None
        self.last_heading = None
        self.gate_rejects = []
        # jets: reported (TRD) and commanded states
        self.trd_rpm = [p.rpm_min] * 3
        self.trd_az = [90.0] * 3
        self.trd_seen = False
        self.trd_wall = None
        self.cmd_rpm = [p.rpm_min] * 3
        self.cmd_az = [90.0] * 3
        self.model_thrust = [p.t_idle] * 3
        self.cmd_thrust = [0.0] * 3
        self.heading_rejects = []
        self.time_rejects = []
        self.last_answer_wall = 0.0
        self.safe = False
        self.counts = dict(sentences=0, bad_checksum=0, malformed=0, fixes=0, headings=0,
                           no_heading=0, gated=0, resets=0, answers=0, trd=0, trd_bad=0,
                           saturated=0, safe_entries=0, other=0, time_refused=0,
                           duplicates=0, stale=0)
        self.csv = None
        if csv_path:
            self.csv_fh = open(csv_path, "w", newline="")
            self.csv = csv.writer(self.csv_fh)
            self.csv.writerow(["t", "x_meas", "y_meas", "psi_meas", "x", "y", "psi", "vx", "vy",
                               "r", "bx", "by", "bpsi", "X", "Y", "N", "scale",
                               "T1", "a1", "T2", "a2", "T3", "a3"])
        self.next_status = None

    # ---------------------------------------------------------------- geodesy
    def to_local(self, lat, lon):
        p = self.p
        lat0 = math.radians(p.site_lat)
        s = math.sin(lat0)
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        rn = WGS84_A / w                              # prime vertical
        rm = WGS84_A * (1.0 - WGS84_E2) / (w ** 3)    # meridional
        north = math.radians(lat - p.site_lat) * rm
        east = math.radians(lon - p.site_lon) * rn * math.cos(lat0)
        return east, north

    # ---------------------------------------------------------------- jets feedback
    def on_trd(self, line):
        body = nmea_checksum_ok(line)
        if body is None:
            self.counts["trd_bad"] += 1
            return
        f = body.split(",")
        if len(f) < 7 or not f[0].endswith("TRD"):
            self.counts["trd_bad"] += 1
            return
        try:
            n = int(f[1])
            rpm = float(f[2])
            az = float(f[6])
        except ValueError:
            self.counts["trd_bad"] += 1
            return
        if not (1 <= n <= 3) or not math.isfinite(rpm) or not math.isfinite(az):
            self.counts["trd_bad"] += 1
            return
        self.trd_rpm[n - 1] = rpm
        self.trd_az[n - 1] = az % 360.0
        self.trd_seen = True
        self.trd_wall = time.monotonic()
        self.counts["trd"] += 1

    def jet_thrust_from_rpm(self, rpm):
        return self.p.t_max * (max(0.0, rpm) / self.p.rpm_max) ** 2

    def actual_body_force(self):
        """The jets' force (X, Y, N) in the body frame as last reported (TRD), or as modelled."""
        fresh = self.trd_seen and self.trd_wall is not None and \
            (self.p.clock == "lockstep" or time.monotonic() - self.trd_wall < 1.0)
        X = Y = N = 0.0
        for i, (x, y) in enumerate(JETS_XY):
            if fresh:
                t = self.jet_thrust_from_rpm(self.trd_rpm[i])
                a = math.radians(self.trd_az[i])
            else:
                t = self.model_thrust[i]
                a = math.radians(self.cmd_az[i])
            fx, fy = t * math.cos(a), -t * math.sin(a)
            X += fx
            Y += fy
            N += x * fy - y * fx
        return X, Y, N

    # ---------------------------------------------------------------- NMEA intake
    def unwrap_time(self, t):
        if self.last_raw_t is not None and t < self.last_raw_t - 43200.0:
            self.day_offset += 86400.0
        self.last_raw_t = t
        return t + self.day_offset

    def handle_lines(self, lines, datagram):
        """Process one read's lines (a datagram: one fix's sentences); answer each new fix
        exactly once.  Returns the number of answers sent."""
        answered = 0
        decided = False
        loose_time = None
        for line in lines:
            self.counts["sentences"] += 1
            body = nmea_checksum_ok(line)
            if body is None:
                self.counts["bad_checksum"] += 1
                if loose_time is None:
                    loose_time = self.loose_time(line)
                continue
            f = body.split(",")
            kind = f[0][-3:] if len(f[0]) >= 5 else ""
            try:
                if kind == "HDT":
                    self.on_hdt(f)
                elif kind in ("GGA", "RMC"):
                    r = self.on_position(f, kind)
                    if r is not None:
                        decided = True
                        answered += r
                else:
                    self.counts["other"] += 1
            except (ValueError, IndexError, ZeroDivisionError, OverflowError):
                self.counts["malformed"] += 1
        if datagram and not decided and lines and self.t_filter is not None:
            # A fix's datagram with no usable fix in it (corrupted).  Unless the time still
            # legible in the damaged sentence says it is a copy of the fix already answered,
            # answer it from the prediction, so the lockstep plant does not wait.
            if loose_time is not None and self.last_raw_t is not None and \
                    abs(loose_time - self.last_raw_t) < 1e-6:
                self.counts["duplicates"] += 1
            else:
                self.step(None, None, None, dt_nominal=True)
                answered += 1
        return answered

    @staticmethod
    def loose_time(line):
        """The time field of a GGA/RMC whose checksum failed (bookkeeping only, never steered)."""
        i = line.find("GGA,")
        if i < 0:
            i = line.find("RMC,")
        if i < 0:
            return None
        return parse_time(line[i + 4:].split(",", 1)[0])

    def on_hdt(self, f):
        if len(f) < 3 or f[2] != "T" or f[1] == "":
            self.counts["malformed"] += 1
            return
        h = float(f[1])
        if not math.isfinite(h) or h < 0.0 or h > 360.0:
            self.counts["malformed"] += 1
            return
        self.pending_heading = wrap_pi(math.radians(90.0 - h))
        self.counts["headings"] += 1

    def on_position(self, f, kind):
        """A GGA or RMC.  Returns None when the sentence is unusable, else the number of
        answers sent for it (0 or 1)."""
        if len(f) < 7:
            raise ValueError
        if kind == "GGA":
            t = parse_time(f[1])
            lat = parse_latlon(f[2], f[3], 2)
            lon = parse_latlon(f[4], f[5], 3)
            try:
                q = int(f[6])
            except ValueError:
                q = 0
            valid = q in (1, 2, 3, 4, 5)
        else:
            t = parse_time(f[1])
            valid = f[2] == "A" and (len(f) < 13 or f[12][:1] not in ("N", "E", "M", "S"))
            lat = parse_latlon(f[3], f[4], 2)
            lon = parse_latlon(f[5], f[6], 3)
        if t is None or lat is None or lon is None or not valid:
            self.counts["malformed"] += 1
            return None
        if self.last_raw_t is not None:
            back = self.last_raw_t - t
            if back < -43200.0:
                back += 86400.0      # across midnight, backwards
            elif back > 43200.0:
                back -= 86400.0      # across midnight, forwards
            if abs(back) < 1e-6:
                # The fix already answered, again: the RMC after its GGA, a duplicated datagram
                # (not answered: a second set would answer the *next* fix in lockstep), or the
                # rig resending the first fix because no answer reached it (answered).
                if time.monotonic() - self.last_answer_wall >= 0.3:
                    self.answer_again()
                    return 1
                if kind == "GGA":
                    self.counts["duplicates"] += 1
                return 0
            if 0.0 < back <= 5.0:
                # a late (reordered) fix: older than the one answered; neither used nor answered
                self.counts["stale"] += 1
                return 0
        tu = self.unwrap_time(t)
        east, north = self.to_local(lat, lon)
        self.step(tu, (east, north), self.pending_heading)
        self.pending_heading = None
        return 1

    # ---------------------------------------------------------------- the loop
    def step(self, t, pos, psi_meas, dt_nominal=False):
        p = self.p
        kx, ky, kp = self.kf
        if dt_nominal:
            t = self.t_filter + 1.0 / p.fix_rate
        # ---- initialise
        if kx.x is None:
            if psi_meas is not None:
                self.last_heading = psi_meas
                self.last_heading_t = t
            if pos is None or self.last_heading is None:
                self.t_filter = t
                if pos is not None:
                    self.counts["no_heading"] += 1
                self.send_idle()
                return
            psi0 = self.last_heading
            ax, ay = self.antenna_offset(psi0)
            kx.reset(pos[0] - ax)
            ky.reset(pos[1] - ay)
            kp.reset(psi0)
            self.t_filter = t
            self.t_last_fix = t
            log_limited("first", "first fix: x %.2f m, y %.2f m, heading %.1f deg (target %.1f, %.1f, %.1f deg)"
                % (kx.x[0], ky.x[0], 90.0 - math.degrees(psi0), p.target_x, p.target_y,
                   90.0 - math.degrees(p.target_psi)))
            self.next_status = t + 60.0
            self.control(t, pos, psi0)
            return
        dt = t - self.t_filter
        if -1.0 <= dt <= 0.0 and pos is not None:
            dt = 0.0  # the filter ran ahead on a prediction-only answer: update, do not predict
            t = self.t_filter
        elif dt <= 0.0 or dt > 30.0:
            # An old, repeated or far-future time (a reordered or stale datagram, a receiver's
            # clock jump): not believed; answered with the last command.  Five fixes in a row
            # that agree among themselves (0 < step <= 2 s) are a new time base.
            self.counts["time_refused"] += 1
            tr = self.time_rejects
            if tr and 0.0 < t - tr[-1] <= 2.0:
                tr.append(t)
            else:
                del tr[:]
                tr.append(t)
            if len(tr) >= 5:
                log_limited("time", "receiver time jumped by %.1f s and stayed: new time base"
                            % dt)
                self.counts["resets"] += 1
                del tr[:]
                self.t_filter = t
                self.t_last_fix = t
                if self.last_heading_t is not None:
                    self.last_heading_t = t
            self.answer_again()
            return
        del self.time_rejects[:]
        # ---- predict with the jets' force (earth frame), per unit mass / inertia
        X, Y, N = self.actual_body_force()
        c, s = math.cos(kp.x[0]), math.sin(kp.x[0])
        FxI, FyI = c * X - s * Y, s * X + c * Y
        kx.predict(dt, FxI / p.m_eff)
        ky.predict(dt, FyI / p.m_eff)
        kp.predict(dt, N / p.i_eff)
        self.t_filter = t
        # ---- heading update (gate: 15 deg from the estimate; 5 agreeing outliers reset)
        if psi_meas is None:
            self.counts["no_heading"] += 1
        else:
            y, sv = kp.innovation(psi_meas)
            if abs(y) < max(math.radians(15.0), 6.0 * math.sqrt(sv)):
                kp.update(psi_meas)
                self.last_heading = psi_meas
                self.last_heading_t = t
                self.heading_rejects = []
            else:
                self.counts["gated"] += 1
                self.heading_rejects.append(psi_meas)
                hr = self.heading_rejects[-5:]
                if len(hr) >= 5:
                    if max(abs(wrap_pi(h - hr[-1])) for h in hr) < math.radians(5.0):
                        log_limited("hdgjump", "heading jumped %.1f deg and stayed: yaw estimate re-centred"
                            % math.degrees(y))
                        self.counts["resets"] += 1
                        kp.reset(psi_meas)
                        self.last_heading = psi_meas
                        self.last_heading_t = t
                    self.heading_rejects = []
        # ---- position update (gate: 25 m from the estimate; 5 agreeing outliers reset)
        if pos is not None:
            ax, ay = self.antenna_offset(kp.x[0])
            zx, zy = pos[0] - ax, pos[1] - ay
            ex, sx = kx.innovation(zx)
            ey, sy = ky.innovation(zy)
            d = math.hypot(ex, ey)
            if d < max(25.0, 6.0 * math.sqrt(max(sx, sy))):
                kx.update(zx)
                ky.update(zy)
                self.gate_rejects = []
                self.t_last_fix = t
                self.counts["fixes"] += 1
            else:
                self.counts["gated"] += 1
                self.gate_rejects.append((zx, zy))
                if len(self.gate_rejects) >= 5:
                    xs = [g[0] for g in self.gate_rejects[-5:]]
                    ys = [g[1] for g in self.gate_rejects[-5:]]
                    if max(xs) - min(xs) < 10.0 and max(ys) - min(ys) < 10.0:
                        log_limited("posjump", "position jumped %.1f m and stayed: estimator re-centred" % d)
                        self.counts["resets"] += 1
                        kx.reset(zx)
                        ky.reset(zy)
                        self.t_last_fix = t
                    self.gate_rejects = []
        self.control(t, pos, psi_meas)

    def antenna_offset(self, psi):
        p = self.p
        if p.ant_x == 0.0 and p.ant_y == 0.0:
            return 0.0, 0.0
        c, s = math.cos(psi), math.sin(psi)
        return c * p.ant_x - s * p.ant_y, s * p.ant_x + c * p.ant_y

    def control(self, t, pos, psi_meas):
        p = self.p
        kx, ky, kp = self.kf
        heading_age = t - self.last_heading_t if self.last_heading_t is not None else 1e9
        fix_age = t - self.t_last_fix if self.t_last_fix is not None else 1e9
        if heading_age > p.heading_timeout or fix_age > p.fix_timeout:
            if not self.safe:
                self.safe = True
                self.counts["safe_entries"] += 1
                log_limited("safe", "safe state at t=%.1f: %s for more than %.1f s; jets to idle, azimuths held"
                    % (t, "no heading" if heading_age > p.heading_timeout else "no fix",
                       p.heading_timeout))
            self.send_idle()
            return
        if self.safe:
            self.safe = False
            log_limited("resume", "fixes and heading back at t=%.1f: control resumed" % t)
        dt = 1.0 / p.fix_rate
        ex = kx.x[0] - p.target_x
        ey = ky.x[0] - p.target_y
        epsi = wrap_pi(kp.x[0] - p.target_psi)
        vx, vy, r = kx.x[1], ky.x[1], kp.x[1]
        # PD + integral in the earth frame
        FxI = -p.kp_xy * ex - p.kd_xy * vx - p.ki_xy * self.integ[0]
        FyI = -p.kp_xy * ey - p.kd_xy * vy - p.ki_xy * self.integ[1]
        Nz = -p.kp_psi * epsi - p.kd_psi * r - p.ki_psi * self.integ[2]
        psi = kp.x[0]
        c, s = math.cos(psi), math.sin(psi)
        X = c * FxI + s * FyI
        Y = -s * FxI + c * FyI
        forces, scale = self.alloc.allocate((X, Y, Nz))
        saturated = scale < 0.999
        if saturated:
            self.counts["saturated"] += 1
        # conditional integration (anti-windup): hold the integral while saturated, and while
        # far from station (the transient is the proportional term's job)
        if not saturated and math.hypot(ex, ey) < 8.0 and abs(epsi) < math.radians(20.0):
            self.integ[0] += ex * dt
            self.integ[1] += ey * dt
            self.integ[2] += epsi * dt
        lim = p.int_limit_n / max(p.ki_xy, 1e-9)
        self.integ[0] = max(-lim, min(lim, self.integ[0]))
        self.integ[1] = max(-lim, min(lim, self.integ[1]))
        limn = p.int_limit_nm / max(p.ki_psi, 1e-9)
        self.integ[2] = max(-limn, min(limn, self.integ[2]))
        self.command(forces)
        if self.csv is not None:
            row = [t, pos[0] if pos else "", pos[1] if pos else "",
                   psi_meas if psi_meas is not None else "", kx.x[0], ky.x[0], kp.x[0], vx, vy, r,
                   kx.x[2], ky.x[2], kp.x[2], X, Y, Nz, scale]
            for i in range(3):
                row += [self.cmd_thrust[i], self.cmd_az[i]]
            self.csv.writerow(["%.4f" % v if isinstance(v, float) else v for v in row])
        if self.next_status is not None and t >= self.next_status:
            self.next_status += 60.0
            log("fix %d: error %.2f m, %.2f deg  demand (%.1f, %.1f) kN %.0f kN m  bias est "
                "(%.1f, %.1f) kN  thrusts %s kN" % (
                    self.counts["fixes"], math.hypot(ex, ey),
                    math.degrees(epsi), X / 1e3, Y / 1e3, Nz / 1e3,
                    kx.x[2] * p.m_eff / 1e3, ky.x[2] * p.m_eff / 1e3,
                    "/".join("%.1f" % (v / 1e3) for v in self.cmd_thrust)))

    def command(self, forces):
        p = self.p
        thr, az = [], []
        for i, (fx, fy) in enumerate(forces):
            t = math.hypot(fx, fy)
            if t > 1.0:
                a = math.degrees(math.atan2(-fy, fx)) % 360.0
            else:
                a = self.cmd_az[i]
            # while a jet is still turning towards its new azimuth, push less (cos of the error
            # between the demanded and the reported azimuth): no thrust the wrong way
            err = math.radians(wrap_180(a - self.trd_az[i])) if self.trd_seen else 0.0
            t_eff = t * max(0.0, math.cos(err))
            thr.append(t_eff)
            az.append(a)
        self.send(thr, az)

    def send(self, thrusts, azimuths):
        p = self.p
        self.cmd_thrust = list(thrusts)
        out = []
        for i in range(3):
            t = max(0.0, min(p.t_max, thrusts[i]))
            rpm = p.rpm_max * math.sqrt(t / p.t_max)
            rpm = int(round(max(p.rpm_min, min(p.rpm_max, rpm))))
            a = round(azimuths[i] % 360.0, 1)
            if a >= 360.0:
                a = 0.0
            self.cmd_rpm[i] = rpm
            self.cmd_az[i] = a
            # first-order model of the achieved thrust, used only without TRD
            tau = 2.0
            tgt = self.jet_thrust_from_rpm(rpm)
            self.model_thrust[i] += (tgt - self.model_thrust[i]) * min(1.0, (1.0 / p.fix_rate) / tau)
            out.append(nmea_sentence("RCTRC,%d,%d,R,,V,%.1f,B,C" % (i + 1, rpm, a)))
        self.jets.send("".join(out))
        self.last_answer_wall = time.monotonic()
        self.counts["answers"] += 1

    def send_idle(self):
        self.send([0.0, 0.0, 0.0], list(self.cmd_az))

    def answer_again(self):
        self.send(list(self.cmd_thrust), list(self.cmd_az))

    def close(self):
        if self.csv is not None:
            try:
                self.csv_fh.close()
            except OSError:
                pass


# --------------------------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description="Independent DP controller (stdlib Python) for dp-hil")
    ap.add_argument("--position", "--gps", dest="position",
                    default=os.environ.get("DP_HIL_POSITION"),
                    help="NMEA input link (udp://HOST:PORT?from=IP:PORT or serial:///dev/X?baud=N)")
    ap.add_argument("--heading", default=os.environ.get("DP_HIL_HEADING"),
                    help="heading link if different from --position")
    ap.add_argument("--jets", default=os.environ.get("DP_HIL_JETS"),
                    help="TRC output link (udp://HOST:PORT?bind=IP:PORT); TRD is read back on it")
    ap.add_argument("--config", default=None, help="the rig's controller TOML ({config})")
    ap.add_argument("--scenario", default=None, help="the rig's scenario TOML ({scenario})")
    ap.add_argument("--omega", type=float, default=0.05,
                    help="closed-loop bandwidth, rad/s (triple pole), default 0.05")
    ap.add_argument("--filter-bw", type=float, default=None,
                    help="estimator bandwidth, rad/s (default 5 x omega)")
    ap.add_argument("--inertia", type=float, default=None,
                    help="yaw inertia incl. added inertia, kg m2 (default: estimated, ~3.4e8)")
    ap.add_argument("--log", default=None, help="per-fix CSV log")
    ap.add_argument("--ready-file", default=None,
                    help="file to write once the links are open (hil --controller-ready file)")
    args = ap.parse_args()
    if not args.position or not args.jets:
        ap.error("--position and --jets (or DP_HIL_POSITION / DP_HIL_JETS) are required")
    fmt = os.environ.get("DP_HIL_JETS_FORMAT", "trc")
    if fmt != "trc":
        log("warning: DP_HIL_JETS_FORMAT is %r; this controller writes TRC only" % fmt)

    p = build_params(args)
    stop = {"flag": False}
    rd, wr = socket.socketpair()
    rd.setblocking(False)
    wr.setblocking(False)
    signal.set_wakeup_fd(wr.fileno())

    def on_signal(signum, frame):
        stop["flag"] = True
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGHUP, on_signal)
    try:
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    except (AttributeError, ValueError):
        pass

    try:
        pos_link = InputLink(args.position)
        hdg_link = None
        if args.heading and args.heading != args.position:
            hdg_link = InputLink(args.heading)
        jets = JetsLink(args.jets)
    except (OSError, ValueError) as e:
        log("cannot open links: %s" % e)
        return 2
    ctl = Controller(p, jets, args.log)
    ready = args.ready_file or (os.environ.get("DP_HIL_READY_FILE")
                                if os.environ.get("DP_HIL_READY_FILE") else None)
    if ready:
        try:
            with open(ready, "w") as fh:
                fh.write("ready\n")
        except OSError:
            pass
    log("running: position %s, jets %s, omega %.3f rad/s, m_eff %.0f t, Iz_eff %.3g kg m2, "
        "clock %s" % (args.position, args.jets, p.omega, p.m_eff / 1e3, p.i_eff, p.clock))

    fds = [pos_link, jets, rd] + ([hdg_link] if hdg_link else [])
    last_fix_wall = time.monotonic()
    last_idle_wall = 0.0
    while not stop["flag"]:
        try:
            r, _, _ = select.select(fds, [], [], 0.1)
        except InterruptedError:
            continue
        except (OSError, ValueError) as e:
            log("select failed: %s" % e)
            break
        if rd in r:
            try:
                while rd.recv(512):
                    pass
            except OSError:
                pass
        # TRD first, so the jets' state is current when the fix is processed
        for line in jets.read_lines():
            ctl.on_trd(line)
        for link in (hdg_link, pos_link):
            if link is None or link not in r:
                continue
            for chunk in link.read_chunks():
                for line in jets.read_lines():
                    ctl.on_trd(line)
                if ctl.handle_lines(chunk, link.datagram) > 0:
                    last_fix_wall = time.monotonic()
        now = time.monotonic()
        # real time only: with no fixes for 2 s keep the drives alive with idle demands (never in
        # lockstep, where a wall-clock command could answer a fix nondeterministically)
        if p.clock != "lockstep" and now - last_fix_wall > p.fix_timeout and \
                now - last_idle_wall > 0.5 and ctl.counts["answers"] > 0:
            if not ctl.safe:
                ctl.safe = True
                ctl.counts["safe_entries"] += 1
                log("no fix for %.1f s (wall clock): jets to idle, azimuths held" % p.fix_timeout)
            ctl.send_idle()
            last_idle_wall = now
    log("stopping: %s" % ", ".join("%s %d" % kv for kv in sorted(ctl.counts.items())))
    ctl.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
