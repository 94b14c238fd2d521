"""The MAVLink flags of ``fwformation run``: validated, and the links opened (CLI glue only)."""

from __future__ import annotations

import math

from fwformation.backends.jsbsim.airframe import find_airframe
from fwformation.errors import MavlinkError
from fwformation.io.mavlink import VehicleLink, form_mask, link_urls, parse_sysids
from fwformation.io.mavlink_stream import MavlinkSession, Streamer

__all__ = ["setup"]


def setup(args, scn, backend_names) -> MavlinkSession | None:
    """Validate the MAVLink flags of ``fwformation run`` and open the links; None if none is used.

    With ``--sitl`` (``--backend mavlink`` only) the links are not opened here:
    :class:`fwformation.backends.sitl.SitlFleet` starts the instances and opens them when the run
    starts. Raises MavlinkError (exit 2) for a bad URL, a busy port, a bad rate or id list, a bad
    signing key, a missing SITL binary.
    """
    urls = [u for u in (args.mavlink or []) if u != "default"]
    if getattr(args, "mavlink_rate", None) is None:
        args.mavlink_rate = min(50.0, 1.0 / scn.dt_s)
    sitl = getattr(args, "sitl", None)
    key_file = getattr(args, "mavlink_signing_key", None)
    form = getattr(args, "mavlink_setpoint", None)
    clock = getattr(args, "mavlink_clock", "vehicle")
    use = args.mavlink is not None or "mavlink" in backend_names
    if not use:
        if args.mavlink_stride is not None or args.mavlink_sysid is not None or args.mavlink_takeover:
            raise MavlinkError("--mavlink-stride/--mavlink-sysid/--mavlink-takeover: need --mavlink (or --backend mavlink)")
        if sitl is not None or key_file is not None or form is not None:
            raise MavlinkError("--sitl/--mavlink-signing-key/--mavlink-setpoint: need --backend mavlink (or --mavlink)")
        if args.realtime:
            return MavlinkSession(scn, Streamer([], "px4", 1.0 / scn.dt_s, scn.dt_s, realtime=True), [], None, True,
                                  args.mavlink_timeout, None, None)
        return None
    if len(backend_names) != 1:
        raise MavlinkError("--mavlink: streams one run; use --backend kinematic, jsbsim or mavlink, not both")
    if not (args.mavlink_timeout > 0 and math.isfinite(args.mavlink_timeout)):
        raise MavlinkError(f"--mavlink-timeout: must be a positive number of seconds, got {args.mavlink_timeout:g}")
    closed = backend_names[0] == "mavlink"
    realtime = bool(args.realtime or (closed and clock == "wall"))
    if args.mavlink_takeover and not (realtime or closed):
        raise MavlinkError("--mavlink-takeover: needs --realtime (an autopilot flies on the wall clock)")
    form, _ = form_mask(args.autopilot, form)
    key = None
    if key_file is not None:
        from fwformation.io.mavlink_signing import load_key

        key = load_key(key_file)
    n = scn.dag.n
    ids = [a.id for a in scn.agents]
    if closed and scn.backend.leader == "virtual":
        raise MavlinkError("--backend mavlink: backend.leader: virtual is not supported; every agent is a vehicle")
    if not (args.mavlink_rate > 0 and math.isfinite(args.mavlink_rate)):
        raise MavlinkError(f"--mavlink-rate: must be a positive number of Hz, got {args.mavlink_rate:g}")
    if sitl is not None:
        if not closed:
            raise MavlinkError("--sitl: starts the vehicles of a closed loop; use it with --backend mavlink")
        if urls or args.mavlink_stride is not None or args.mavlink_sysid is not None:
            raise MavlinkError("--sitl: chooses the links and system ids itself (instance i, system id i+1); "
                               "drop --mavlink URL/--mavlink-stride/--mavlink-sysid")
        if clock != "vehicle":
            raise MavlinkError("--sitl: runs on the vehicles' clock (--mavlink-clock vehicle)")
        from fwformation.backends.sitl import plan_fleet

        fleet = plan_fleet(args, scn, key, form)
        streamer = Streamer([], args.autopilot, args.mavlink_rate, scn.dt_s, realtime=False, takeover=False)
        opts = {"streamer": streamer, "timeout_s": args.mavlink_timeout, "position": "global", "fleet": fleet,
                "clock": "vehicle", "speedup": fleet.speedup, "origin": fleet.origin}
        return MavlinkSession(scn, streamer, streamer.links, opts, False, args.mavlink_timeout, args.autopilot, args.mavlink_rate)
    if getattr(args, "sitl_speedup", None) is not None or getattr(args, "sitl_defaults", None) is not None:
        raise MavlinkError("--sitl-speedup/--sitl-defaults: need --sitl")
    url_list = link_urls(urls, n, args.autopilot, args.mavlink_stride)
    sysids = parse_sysids(args.mavlink_sysid, n)
    links = []
    try:
        for i in range(n):
            name = scn.agents[i].aircraft or scn.backend.aircraft
            data = find_airframe(name).data  # an unknown airframe is an input error (exit 2)
            bank = data["limits"]["max_bank_rad"]
            links.append(VehicleLink(i, ids[i], url_list[i], args.autopilot, sysids[i] if sysids else None, data, bank,
                                     form=form, signing_key=key))
        streamer = Streamer(links, args.autopilot, args.mavlink_rate, scn.dt_s, realtime=realtime, takeover=args.mavlink_takeover)
    except Exception:
        for ln in links:
            ln.close()
        raise
    opts = None
    if closed:
        opts = {"streamer": streamer, "timeout_s": args.mavlink_timeout, "position": args.mavlink_position, "clock": clock}
    sess = MavlinkSession(scn, streamer, links, opts, realtime, args.mavlink_timeout, args.autopilot, args.mavlink_rate)
    return sess
