"""vamex-gcs: the ground-station command line (see docs/groundstation.md).

    vamex-gcs [--connect URL] [--vehicle N] [--timeout S] [--tlog FILE] [--key FILE] COMMAND ...

Commands: upload FILE, download [FILE], clear, arm, disarm, takeoff ALT, start, hold, land,
mode [NAME], param list|get|set|save|load, monitor [--foxglove [PORT]], record FILE.tlog,
plot FILE.tlog, export FILE.tlog FILE.mcap, fly FILE, check FILE, keygen FILE. Exit codes:
groundstation.errors (0 ok, 1 refused/failed, 2 usage, 3 bad file, 4 no answer in time,
130 interrupted).
"""

from __future__ import annotations

import argparse
import faulthandler
import math
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from protocol import mavlink_vamex as mv
from protocol.fast_exit import run_and_exit
from protocol.missions import (
    DEFAULT_LIMITS,
    FRAME_NAMES,
    Home,
    Mission,
    MissionFileError,
    ValidationLimits,
    load_mission,
    save_mission,
)
from protocol.signing import KeyFileError, create_key, load_key
from protocol.wakeup import install_signal_wakeup

from groundstation import modes
from groundstation.command_client import CommandClient
from groundstation.connection import DEFAULT_TIMEOUT_S, DEFAULT_VEHICLE, Connection
from groundstation.errors import (
    EXIT_BAD_FILE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    BadFile,
    GcsError,
    NoAnswer,
    Rejected,
)
from groundstation.mission_client import MissionClient, first_difference, plan_equal
from groundstation.results import command_name

PROG = "vamex-gcs"
HOLD_ON_INTERRUPT_S = 0.5  # `fly` interrupted: how long the hold request may wait for its ACK


def _out(*a) -> None:
    print(*a, flush=True)


def _err(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


# --- argument parsing ------------------------------------------------------------------------
def _common(parser: argparse.ArgumentParser, top: bool) -> None:
    """Options accepted before and after the command (after it they override)."""
    d = (lambda v: v) if top else (lambda v: argparse.SUPPRESS)
    g = parser.add_argument_group("connection")
    g.add_argument("--connect", metavar="URL", default=d(None),
                   help="link URL: zenoh/<prefix>[?...], udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                        "tcpin:HOST:PORT (default: the local zenoh bus, zenoh/vamex/N)")
    g.add_argument("--vehicle", metavar="N", type=int, default=d(DEFAULT_VEHICLE),
                   help="vehicle id = MAVLink system id (default 1)")
    g.add_argument("--timeout", metavar="S", type=float, default=d(DEFAULT_TIMEOUT_S),
                   help="seconds to wait for the vehicle and for each answer (default 10)")
    g.add_argument("--tlog", metavar="FILE", default=d(None),
                   help="record everything sent and received to this .tlog")
    g.add_argument("--hil-tap", nargs="?", const="", default=d(None), metavar="URL",
                   help="zenoh only: also record the flight software's HIL output (<prefix>/fsw: "
                        "HIL_ACTUATOR_CONTROLS = rotor commands) into the tlog; on the GCS link's session, "
                        "or on a session of its own opened with URL (e.g. connected to the simulator's endpoint)")
    g.add_argument("--key", metavar="FILE", default=d(None),
                   help="MAVLink 2 signing key file (see keygen): sign everything sent, as a vehicle started "
                        "with vamex-fsw --gcs-key requires for commands, mission and parameter writes")
    g.add_argument("-q", "--quiet", action="store_true", default=d(False),
                   help="do not print the vehicle's STATUSTEXT messages")


def _limits_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-radius", type=float, default=DEFAULT_LIMITS.max_radius_m, metavar="M",
                   help=f"reject points farther than M from home (default {DEFAULT_LIMITS.max_radius_m:g})")
    p.add_argument("--min-alt", type=float, default=DEFAULT_LIMITS.min_rel_alt_m, metavar="M",
                   help=f"lowest altitude above home (default {DEFAULT_LIMITS.min_rel_alt_m:g})")
    p.add_argument("--max-alt", type=float, default=DEFAULT_LIMITS.max_rel_alt_m, metavar="M",
                   help=f"highest altitude above home (default {DEFAULT_LIMITS.max_rel_alt_m:g})")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description="Ground station for the VaMEx balloon-hexrotor "
                                 "(MAVLink; QGroundControl/MAVProxy conventions).",
                                 epilog="exit codes: 0 ok, 1 refused or failed, 2 usage, 3 bad file, "
                                        "4 no answer in time, 130 interrupted")
    _common(ap, top=True)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def cmd(name: str, help: str, online: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help, description=help)
        if online:  # the commands that never connect take no link options
            _common(p, top=False)
        return p

    p = cmd("upload", "upload a mission file (.plan or QGC WPL 110) with the MAVLink mission protocol")
    p.add_argument("file")
    p.add_argument("--verify", action="store_true", help="download it again and compare")
    _limits_options(p)
    p = cmd("download", "download the vehicle's mission; print it, or write FILE (.plan, else WPL 110)")
    p.add_argument("file", nargs="?")
    cmd("clear", "clear the vehicle's mission (MISSION_CLEAR_ALL)")
    p = cmd("arm", "arm the motors (COMPONENT_ARM_DISARM)")
    p.add_argument("--force", action="store_true", help="skip the pre-arm checks (param2 21196)")
    p = cmd("disarm", "disarm the motors")
    p.add_argument("--force", action="store_true", help="disarm even in flight (param2 21196)")
    p = cmd("takeoff", "take off vertically to ALT metres above home (NAV_TAKEOFF)")
    p.add_argument("alt", type=float)
    p = cmd("start", "start the uploaded mission (MISSION_START)")
    p.add_argument("--first", type=int, default=0, help="first item (default 0)")
    cmd("hold", "hold position (AUTO.LOITER, QGC's Hold; pauses a mission)")
    cmd("land", "land where the vehicle is (NAV_LAND)")
    p = cmd("mode", "show the flight mode, or set it (MISSION, LOITER/HOLD, LAND, TAKEOFF, RTL, ...)")
    p.add_argument("name", nargs="?")

    p = cmd("param", "parameters: list, get NAME, set NAME VALUE, save FILE, load FILE (QGC format)")
    psub = p.add_subparsers(dest="param_command", metavar="ACTION", required=True)
    for name, help, args in (("list", "list all parameters", ()),
                             ("get", "read one parameter", ("name",)),
                             ("set", "write one parameter and verify it", ("name", "value")),
                             ("save", "save all parameters to a QGC parameter file", ("file",)),
                             ("load", "load a QGC parameter file onto the vehicle (each set verified)", ("file",))):
        q = psub.add_parser(name, help=help, description=help)
        _common(q, top=False)
        for a in args:
            q.add_argument(a)

    p = cmd("monitor", "live view: mode, armed, position, velocity, rope, tension, item, link")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--interval", type=float, default=None, metavar="S",
                   help="refresh period (default 0.5 s on a terminal, 1 s otherwise)")
    p.add_argument("--once", action="store_true", help="print one full view (after 1.5 s of listening) and exit")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                   help="also serve the flight live to Foxglove (WebSocket, ws://127.0.0.1:PORT, default 8765)")
    p.add_argument("--foxglove-host", default="127.0.0.1", metavar="HOST",
                   help="address the Foxglove server listens on (default 127.0.0.1; 0.0.0.0 for other machines)")
    p.add_argument("--vehicle-file", default=None, metavar="FILE",
                   help="vehicle file for the 3D scene's sizes (default vehicles/vamex_hexrotor.toml)")
    p = cmd("record", "record a .tlog of everything on the link until Ctrl-C or --duration")
    p.add_argument("file", metavar="FILE.tlog")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p = cmd("plot", "plot a .tlog: tracking, error, rope angle, rotor speeds (PNG)", online=False)
    p.add_argument("file", metavar="FILE.tlog")
    p.add_argument("-o", "--output", default=None, metavar="OUT.png", help="default: FILE.png")
    p.add_argument("--system", type=int, default=None, help="vehicle system id in the log (default: guessed)")
    p = cmd("export", "write a .tlog as MCAP for Foxglove: 3D pose, balloon and rope, setpoint, plots",
            online=False)
    p.add_argument("file", metavar="FILE.tlog")
    p.add_argument("output", metavar="FILE.mcap")
    p.add_argument("--system", type=int, default=None, help="vehicle system id in the log (default: guessed)")
    p.add_argument("--vehicle-file", default=None, metavar="FILE",
                   help="vehicle file for the 3D scene's sizes (default vehicles/vamex_hexrotor.toml)")
    p = cmd("fly", "upload FILE, arm, start, follow the mission to the end, print a summary")
    p.add_argument("file")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="give up after S wall seconds")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _limits_options(p)
    p = cmd("check", "check a mission file offline and print its items (no vehicle needed)", online=False)
    p.add_argument("file")
    _limits_options(p)
    p = cmd("keygen", "create a MAVLink 2 signing key file (random, mode 0600) for --key and vamex-fsw --gcs-key",
            online=False)
    p.add_argument("file")
    p.add_argument("--force", action="store_true", help="replace an existing key file")
    return ap


# --- helpers ---------------------------------------------------------------------------------
def _limits(args) -> ValidationLimits:
    return ValidationLimits(min_rel_alt_m=args.min_alt, max_rel_alt_m=args.max_alt, max_radius_m=args.max_radius,
                            max_speed_m_s=DEFAULT_LIMITS.max_speed_m_s)


def _load(args) -> Mission:
    try:
        return load_mission(args.file, _limits(args))
    except MissionFileError as exc:
        raise BadFile(str(exc)) from None


@contextmanager
def _connected(args):
    if args.timeout <= 0:
        raise GcsError("--timeout must be positive")
    try:
        key = load_key(args.key) if args.key else None
    except KeyFileError as exc:
        raise BadFile(str(exc)) from None
    conn = Connection(args.connect, args.vehicle, timeout_s=args.timeout, tlog_path=args.tlog,
                      statustext_out=None if args.quiet else sys.stderr, hil_tap=args.hil_tap, key=key)
    try:
        conn.wait_vehicle()
        if args.tlog:
            _ask_rotor_scale(conn)   # a recording carries the scaling from its start (plot, export)
        yield conn
    except NoAnswer as exc:
        # a vehicle that refuses unsigned commands just does not answer (VehicleNotFound gives
        # its own hint; a lost link is not a refusal)
        hint = conn.signing_hint() if type(exc) is NoAnswer else None
        if hint:
            raise type(exc)(f"{exc} ({hint})") from None
        raise
    finally:
        conn.close()


def _ask_rotor_scale(conn: Connection) -> None:
    """HIL_ACTUATOR_SCALE now rather than at its next 5 s of wall time: a flight at full speed
    can end before it (fire and forget: a vehicle without it refuses, and rotor commands stay
    fractions of rpm_max)."""
    conn.send(mv.MAVLink_command_long_message(*conn.target, mv.MAV_CMD_REQUEST_MESSAGE, 0,
                                              mv.MAVLINK_MSG_ID_HIL_ACTUATOR_SCALE, 0, 0, 0, 0, 0, 0))


def _wait_heartbeat(conn: Connection, pred, timeout_s: float):
    """Wait for a vehicle heartbeat that satisfies pred (the last one counts too). One is
    asked for at once (REQUEST_MESSAGE 0) so as not to wait for the next 1 Hz one; a vehicle
    that refuses the request is simply waited for."""
    if conn.heartbeat is not None and pred(conn.heartbeat):
        return conn.heartbeat
    got = []

    def grab(m):
        if m.get_type() == "HEARTBEAT" and pred(m):
            got.append(m)

    conn.add_listener(grab)
    try:
        try:
            CommandClient(conn, retries=0).request_message(mv.MAVLINK_MSG_ID_HEARTBEAT, check=False)
        except NoAnswer:
            pass
        if got:
            return got[0]
        return conn.wait_for(lambda m: m.get_type() == "HEARTBEAT" and pred(m), timeout_s)
    finally:
        conn.remove_listener(grab)


def _item_table(items) -> list[str]:
    rows = []
    for it in items:
        params = " ".join("nan" if math.isnan(v) else f"{v:g}" for v in it.params4)
        rows.append(f"  {it.seq:3d}  {it.name:17s} {FRAME_NAMES.get(it.frame, it.frame):24s} "
                    f"[{params}]  lat {it.x / 1e7 if it.is_global else it.x / 1e4:.7f}  "
                    f"lon {it.y / 1e7 if it.is_global else it.y / 1e4:.7f}  alt {it.z:g}")
    return rows


def _not_yet(ack) -> None:
    """Progress of a patient command: IN_PROGRESS, or TEMPORARILY_REJECTED and asked again."""
    name = command_name(ack.command)
    if ack.result == mv.MAV_RESULT_TEMPORARILY_REJECTED:
        _err(f"{name}: temporarily rejected, asking again (up to --timeout)")
    else:
        _err(f"{name}: in progress {ack.progress} %")


def _home(conn: Connection, cc: CommandClient) -> Home | None:
    """Home from HOME_POSITION (requested), else from GLOBAL_POSITION_INT (alt - relative_alt)."""
    try:
        hp = cc.fetch("HOME_POSITION", timeout_s=min(conn.timeout_s, 2.0))
    except (NoAnswer, Rejected):
        hp = None
    if hp is not None:
        return Home(hp.latitude / 1e7, hp.longitude / 1e7, hp.altitude / 1000.0)
    gp = conn.latest.get("GLOBAL_POSITION_INT") or conn.wait_type("GLOBAL_POSITION_INT", min(conn.timeout_s, 2.0))
    if gp is not None:
        return Home(gp.lat / 1e7, gp.lon / 1e7, (gp.alt - gp.relative_alt) / 1000.0)
    return None


# --- commands --------------------------------------------------------------------------------
def cmd_keygen(args) -> int:
    try:
        create_key(args.file, overwrite=args.force)
    except KeyFileError as exc:
        raise BadFile(str(exc)) from None
    _out(f"wrote a new signing key to {args.file} (mode 0600); use it with vamex-fsw --gcs-key {args.file} "
         f"and vamex-gcs --key {args.file}")
    return EXIT_OK


def cmd_check(args) -> int:
    mission = _load(args)
    h = mission.home
    _out(f"{args.file}: OK, {len(mission.items)} items, home {h.lat_deg:.7f} {h.lon_deg:.7f} {h.alt_m:.3f} m")
    for row in _item_table(mission.items):
        _out(row)
    return EXIT_OK


def _progress_printer(what: str):
    last = [-1.0]

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if done == total or now - last[0] > 0.5:
            last[0] = now
            _err(f"{what}: {done}/{total}")

    return show


def cmd_upload(args) -> int:
    mission = _load(args)  # the whole file is checked before anything is sent
    with _connected(args) as conn:
        mc = MissionClient(conn)
        t0 = time.monotonic()
        mc.upload(mission.items)
        _out(f"uploaded {len(mission.items)} items from {args.file} to vehicle {conn.vehicle_id} "
             f"in {1000 * (time.monotonic() - t0):.0f} ms ({mc.resends} resends); vehicle answered MAV_MISSION_ACCEPTED")
        if args.verify:
            got = mc.download()
            if not plan_equal(got, mission.items):
                diff = first_difference(got, mission.items)
                raise Rejected(f"verification failed: the vehicle holds {len(got)} items, differing from the file "
                               f"at item {diff}")
            _out(f"verified: the vehicle's mission equals {args.file}")
    return EXIT_OK


def cmd_download(args) -> int:
    with _connected(args) as conn:
        mc = MissionClient(conn)
        items = mc.download()
        if not items:
            _out(f"vehicle {conn.vehicle_id} holds no mission")
            if args.file:
                raise Rejected(f"{args.file} not written: the vehicle has no mission (0 items)")
            return EXIT_OK
        _out(f"vehicle {conn.vehicle_id} mission: {len(items)} items")
        for row in _item_table(items):
            _out(row)
        if args.file:
            home = _home(conn, CommandClient(conn))
            if home is None:
                _err("warning: no HOME_POSITION from the vehicle; writing the default home")
                home = Home()
            save_mission(Mission(items=tuple(items), home=home), args.file)
            _out(f"wrote {args.file}")
    return EXIT_OK


def cmd_clear(args) -> int:
    with _connected(args) as conn:
        MissionClient(conn).clear()
        _out(f"vehicle {conn.vehicle_id}: mission cleared (MAV_MISSION_ACCEPTED)")
    return EXIT_OK


def _arm_disarm(args, arm: bool) -> int:
    with _connected(args) as conn:
        cc = CommandClient(conn)
        cc.progress_out = _not_yet
        ack = cc.arm(args.force, patience_s=conn.timeout_s) if arm else cc.disarm(args.force)
        _out(f"vehicle {conn.vehicle_id}: {ack.describe()}")
        hb = _wait_heartbeat(conn, lambda m: modes.is_armed(m) == arm, conn.timeout_s)
        if hb is None:
            raise Rejected(f"vehicle {conn.vehicle_id} accepted but its heartbeat still says "
                           f"{'disarmed' if arm else 'armed'}")
        _out(f"vehicle {conn.vehicle_id} is {'armed' if arm else 'disarmed'}")
    return EXIT_OK


def cmd_arm(args) -> int:
    return _arm_disarm(args, True)


def cmd_disarm(args) -> int:
    return _arm_disarm(args, False)


def cmd_takeoff(args) -> int:
    if not (math.isfinite(args.alt) and args.alt > 0):
        raise GcsError(f"takeoff altitude must be a positive number of metres above home, not {args.alt:g}")
    with _connected(args) as conn:
        cc = CommandClient(conn)
        home = _home(conn, cc)
        if home is None:
            raise NoAnswer(f"vehicle {conn.vehicle_id} sent neither HOME_POSITION nor GLOBAL_POSITION_INT: "
                           f"cannot turn {args.alt:g} m above home into an altitude")
        ack = cc.takeoff(home.alt_m + args.alt)
        _out(f"vehicle {conn.vehicle_id}: {ack.describe()} (to {args.alt:g} m above home, "
             f"{home.alt_m + args.alt:.2f} m AMSL)")
    return EXIT_OK


def cmd_start(args) -> int:
    with _connected(args) as conn:
        ack = CommandClient(conn).mission_start(args.first)
        _out(f"vehicle {conn.vehicle_id}: {ack.describe()}")
    return EXIT_OK


def _set_mode(conn: Connection, name: str) -> None:
    canonical, _, _ = modes.lookup(name)
    ack = CommandClient(conn).set_mode(canonical)
    _out(f"vehicle {conn.vehicle_id}: {ack.describe()}")
    hb = _wait_heartbeat(conn, lambda m: modes.mode_name(m) == canonical, conn.timeout_s)
    if hb is None:
        raise Rejected(f"vehicle {conn.vehicle_id} accepted {canonical} but reports mode "
                       f"{modes.mode_name(conn.heartbeat)}")
    _out(f"vehicle {conn.vehicle_id} mode {canonical} ({modes.dotted_name(canonical)})")


def cmd_hold(args) -> int:
    with _connected(args) as conn:
        _set_mode(conn, "LOITER")
    return EXIT_OK


def cmd_land(args) -> int:
    with _connected(args) as conn:
        ack = CommandClient(conn).land()
        _out(f"vehicle {conn.vehicle_id}: {ack.describe()}")
    return EXIT_OK


def cmd_mode(args) -> int:
    if args.name:
        try:
            modes.lookup(args.name)
        except ValueError as exc:
            raise GcsError(str(exc)) from None
    with _connected(args) as conn:
        if not args.name:
            hb = conn.heartbeat
            name = modes.mode_name(hb)
            _out(f"vehicle {conn.vehicle_id} mode {name} ({modes.dotted_name(name)}), "
                 f"{'armed' if modes.is_armed(hb) else 'disarmed'}")
            return EXIT_OK
        _set_mode(conn, args.name)
    return EXIT_OK


def _parse_value(text: str) -> float | int:
    try:
        return int(text, 0)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            raise GcsError(f"parameter value {text!r} is not a number") from None


def cmd_param(args) -> int:
    from groundstation.param_client import (
        ParamClient,
        load_param_file,
        save_param_file,
        short_value,
    )

    action = args.param_command
    entries = load_param_file(args.file) if action == "load" else None  # BadFile before connecting
    value = _parse_value(args.value) if action == "set" else None
    with _connected(args) as conn:
        pc = ParamClient(conn)
        if action == "list":
            show = sys.stderr.isatty() and not args.quiet
            params = pc.list(progress=_progress_printer("parameters") if show else None)
            for p in params.values():
                _out(f"{p.name:16s} {p.text():>14s}  {p.type_name}")
            _out(f"{len(params)} parameters")
        elif action == "get":
            p = pc.get(args.name)
            _out(f"{p.name} = {p.text()} ({p.type_name})")
        elif action == "set":
            p = pc.set(args.name, value)
            _out(f"{p.name} = {p.text()} ({p.type_name}), verified: the vehicle reports the new value")
        elif action == "save":
            params = pc.list()
            save_param_file(args.file, params.values(), conn.vehicle_id)
            _out(f"saved {len(params)} parameters of vehicle {conn.vehicle_id} to {args.file}")
        elif action == "load":
            params = pc.list()
            for e in entries:
                if e.name not in params:
                    raise BadFile(f"{args.file}: line {e.line}: parameter {e.name} does not exist on vehicle "
                                  f"{conn.vehicle_id} (nothing was changed)")
                if params[e.name].type != e.type:
                    raise BadFile(f"{args.file}: line {e.line}: {e.name} has type {e.type} in the file but "
                                  f"{params[e.name].type} ({params[e.name].type_name}) on the vehicle "
                                  f"(nothing was changed)")
            changed, failed = 0, []
            for e in entries:
                if params[e.name].value == e.value:
                    continue
                try:
                    pc.set(e.name, e.value)
                    changed += 1
                    _out(f"{e.name} = {short_value(e.value, e.type)}")
                except (Rejected, NoAnswer) as exc:
                    failed.append(f"{e.name} (line {e.line}): {exc}")
            _out(f"loaded {args.file}: {changed} changed, {len(entries) - changed - len(failed)} already equal, "
                 f"{len(failed)} failed")
            if failed:
                raise Rejected("some parameters were not set:\n  " + "\n  ".join(failed))
    return EXIT_OK


def cmd_monitor(args) -> int:
    live = None
    if args.foxglove is not None:
        from groundstation.foxglove_out import LiveServer

        if not 0 <= args.foxglove <= 65535:
            raise GcsError(f"--foxglove: port must be 0..65535, got {args.foxglove}")
        live = LiveServer(args.foxglove, args.foxglove_host, args.vehicle_file)
        _err(f"Foxglove: open connection {live.url} (Foxglove WebSocket)")
    try:
        return _monitor(args, live)
    finally:
        if live is not None:
            live.close()


def _monitor(args, live) -> int:
    from groundstation.monitor import MonitorView

    with _connected(args) as conn:
        if live is not None:
            conn.add_listener(live.feed)
            _ask_rotor_scale(conn)   # /rotors in rpm from the start
        view = MonitorView(conn)
        if args.once:
            conn.pump(1.5)
            for line in view.lines():
                _out(line)
            return EXIT_OK
        tty = sys.stdout.isatty()
        interval = args.interval or (0.5 if tty else 1.0)
        end = None if args.duration is None else time.monotonic() + args.duration
        shown = 0
        try:
            while end is None or time.monotonic() < end:
                conn.pump(min(interval, max(0.0, end - time.monotonic())) if end else interval)
                if tty:
                    lines = view.lines()
                    if shown:
                        sys.stdout.write(f"\x1b[{shown}F")
                    sys.stdout.write("".join(f"\x1b[2K{ln}\n" for ln in lines))
                    sys.stdout.flush()
                    shown = len(lines)
                else:
                    _out(view.one_line())
        except KeyboardInterrupt:
            pass
    return EXIT_OK


def cmd_record(args) -> int:
    if args.tlog:
        raise GcsError("record writes FILE.tlog itself; do not give --tlog as well")
    args.tlog = args.file
    t0 = time.monotonic()
    with _connected(args) as conn:
        _err(f"recording vehicle {conn.vehicle_id} on {conn.url} to {args.file}"
             + (f" for {args.duration:g} s" if args.duration else " (Ctrl-C to stop)"))
        try:
            if args.duration is not None:
                conn.pump(args.duration)
            else:
                while True:
                    conn.pump(1.0)
        except KeyboardInterrupt:
            pass
        records = conn.tlog.records
    _out(f"recorded {records} records in {time.monotonic() - t0:.1f} s to {args.file}")
    return EXIT_OK


def cmd_plot(args) -> int:
    from groundstation.plots import plot_tlog

    out, stats = plot_tlog(args.file, args.output, args.system)
    _out(f"wrote {out}")
    for k, v in stats.items():
        _out(f"  {k}: {v:.3f}" if isinstance(v, float) else f"  {k}: {v}")
    return EXIT_OK


def cmd_export(args) -> int:
    from groundstation.foxglove_out import export_tlog

    stats = export_tlog(args.file, args.output, args.vehicle_file, args.system)
    if stats["truncated"]:
        _err(f"{PROG}: warning: {args.file} ends inside a record (cut off); exported the complete records before it")
    if stats["bad_frames"] or stats["bad_bytes"]:
        _err(f"{PROG}: warning: {args.file}: skipped {stats['bad_frames']} corrupt frame(s) and "
             f"{stats['bad_bytes']} byte(s) not understood")
    _out(f"wrote {args.output}")
    for k, v in stats.items():
        _out(f"  {k}: {v:.3f}" if isinstance(v, float) else f"  {k}: {v}")
    return EXIT_OK


def cmd_fly(args) -> int:
    from groundstation.flight import MissionFollower

    mission = _load(args)
    name = Path(args.file).name
    with _connected(args) as conn:
        cc = CommandClient(conn)
        mc = MissionClient(conn)
        mc.upload(mission.items)
        _err(f"uploaded {len(mission.items)} items ({mc.resends} resends)")
        cc.progress_out = _not_yet
        ack = cc.arm(patience_s=conn.timeout_s)
        _err(f"{ack.describe()}")
        follower = MissionFollower(conn, mission, show_progress=not args.no_progress, desc=f"fly {name}")
        follower.start_recording()
        ack = cc.mission_start()
        _err(f"{ack.describe()}")
        try:
            summary = follower.follow(args.max_time)
        except KeyboardInterrupt:
            _err("interrupted: asking the vehicle to hold position")
            conn.timeout_s = min(conn.timeout_s, HOLD_ON_INTERRUPT_S)  # the whole stop within 2 s
            try:
                cc.set_mode("LOITER")
            except GcsError as exc:
                _err(f"hold failed: {exc}")
            raise
        for line in summary.lines(name):
            _out(line)
        if not summary.ok:
            raise Rejected(summary.reason)
    return EXIT_OK


COMMANDS = {
    "upload": cmd_upload, "download": cmd_download, "clear": cmd_clear, "arm": cmd_arm, "disarm": cmd_disarm,
    "takeoff": cmd_takeoff, "start": cmd_start, "hold": cmd_hold, "land": cmd_land, "mode": cmd_mode,
    "param": cmd_param, "monitor": cmd_monitor, "record": cmd_record, "plot": cmd_plot, "export": cmd_export,
    "fly": cmd_fly,
    "check": cmd_check, "keygen": cmd_keygen,
}


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main(argv=None) -> int:
    # SIGTERM ends a command as Ctrl-C does (a process manager's stop gets the same cleanup: the
    # tlog closed, `fly` asking the vehicle to hold), and either signal ends a wait at once
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    install_signal_wakeup()
    faulthandler.register(signal.SIGUSR2, all_threads=True)  # kill -USR2 PID: every thread's stack on stderr
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except GcsError as exc:
        _err(f"{PROG}: error: {exc}")
        return exc.exit_code
    except MissionFileError as exc:
        _err(f"{PROG}: error: {exc}")
        return EXIT_BAD_FILE
    except KeyboardInterrupt:
        _err(f"{PROG}: interrupted")
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stdout = None
        return EXIT_OK


def run() -> None:
    """Console-script entry: main(), then an immediate process exit (protocol/fast_exit.py)."""
    run_and_exit(main)


if __name__ == "__main__":
    run()
