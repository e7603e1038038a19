"""The target as one service with thin transports (issue 25): the layering the
architecture promises, and every transport's sets, starts and stops going through the
same service methods."""

from __future__ import annotations

import time

import pytest
from test_layout import _imports

from conftest import ROOT, free_port

TRANSPORTS = {"auvrig.target.zenoh_server", "auvrig.target.mavlink",
              "auvrig.target.mavlink_link", "auvrig.target.mavlink_services",
              "auvrig.target.mavlink_streams"}
#: the MAVLink transport's own layers (link, services, streams) beside its endpoint
MAVLINK = {"auvrig.target.mavlink", "auvrig.target.mavlink_link",
           "auvrig.target.mavlink_services", "auvrig.target.mavlink_streams"}
SERVICE_SIDE = ("service", "run", "logstore", "config", "paramstore", "loop", "io",
                "logproc", "manifest", "scopes", "offline", "clock", "stats")


def _target_imports(module: str) -> set[str]:
    return {name for _, name in _imports(ROOT / "target" / f"{module}.py")}


def test_the_service_and_its_runs_import_no_transport():
    for module in SERVICE_SIDE:
        names = _target_imports(module)
        assert not names & TRANSPORTS, (module, names & TRANSPORTS)
        assert "auvrig.target.daemon" not in names, module
        text = (ROOT / "target" / f"{module}.py").read_text()
        assert "import zenoh" not in text and "pymavlink" not in text, module
    # a run is given its outlets: it does not import the service
    assert "auvrig.target.service" not in _target_imports("run")


def test_transports_import_the_service_never_each_other():
    assert "auvrig.target.service" in _target_imports("zenoh_server")
    assert not _target_imports("zenoh_server") & MAVLINK
    for module in ("mavlink", "mavlink_link", "mavlink_services", "mavlink_streams"):
        names = _target_imports(module)
        assert "auvrig.target.zenoh_server" not in names, module
        assert "auvrig.target.daemon" not in names, module
        assert "auvrig.target.service" not in names or module == "mavlink", module


def test_no_file_of_the_target_is_large():
    sizes = {p.name: len(p.read_text().splitlines()) for p in (ROOT / "target").glob("*.py")}
    assert sizes["daemon.py"] < 300, sizes["daemon.py"]
    assert not {k: v for k, v in sizes.items() if v > 500}, sizes


def test_every_mavlink_message_handled_belongs_to_one_service():
    from auvrig.target.mavlink import SERVICES

    owners: dict[str, str] = {}
    for svc in SERVICES:
        for kind, method in svc.handles.items():
            assert kind not in owners, (kind, owners.get(kind), svc.__name__)
            assert callable(getattr(svc, method, None)), (svc.__name__, method)
            owners[kind] = svc.__name__
        assert svc.changing <= set(svc.handles), svc.__name__
    # what a read-only endpoint refuses: every set, command and log message
    from auvrig.target.mavlink import CHANGING

    assert {"PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "LOG_REQUEST_DATA",
            "LOG_ERASE"} <= CHANGING


def test_zenoh_mavlink_and_foxglove_sets_starts_and_stops_are_the_same_service_calls(
        tmp_path, monkeypatch):
    import foxglove
    from test_foxglove import _named_client
    from test_mavlink import RawGcs, _free_udp_port, _wire_names

    from auvrig.host.bridge import Bridge
    from auvrig.host.client import Target as Client
    from auvrig.shared.mavmap import param_ids
    from auvrig.target import service
    from auvrig.target.daemon import Daemon, DaemonConfig

    calls: list[tuple[str, str]] = []
    for method in ("set_params", "start", "stop"):
        real = getattr(service.Target, method)

        def spy(self, *a, _real=real, _name=method, **kw):
            source = a[1] if _name == "set_params" and len(a) > 1 else kw.get("source", "")
            calls.append((_name, source))
            return _real(self, *a, **kw)

        monkeypatch.setattr(service.Target, method, spy)
    port, gcs_port = free_port(), _free_udp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg = DaemonConfig(name="svc1", listen=[endpoint], log_dir=str(tmp_path / "logs"),
                       realtime_priority=0,
                       mavlink={"url": f"udpout:127.0.0.1:{gcs_port}"})
    daemon = Daemon(cfg)
    gcs = RawGcs(gcs_port)
    daemon.open()
    try:
        with Client("svc1", endpoint, 5.0) as host:
            host.wait_alive(10.0)
            host.load("paper-pool")
            host.start(duration_s=0)                           # Zenoh: start
            host.set_params({"fin_ctrl.K": 1.25})             # Zenoh: set
            with Bridge(host, port=0) as bridge:              # Foxglove: set
                client = _named_client(bridge, 1)  # as through the bridge's own port
                deadline = time.monotonic() + 10
                while not bridge.on_get_parameters(client, []) and time.monotonic() < deadline:
                    time.sleep(0.05)
                bridge.on_set_parameters(client, [foxglove.Parameter("fin_ctrl.K", value=1.5)])
                assert bridge.wait_idle()
            gcs.recv("HEARTBEAT")
            ids = param_ids(_wire_names("paper-pool"))
            gcs.mav.param_set_send(1, 1, ids["fin_ctrl.K"].encode(), 1.75,
                                   gcs.m.MAV_PARAM_TYPE_REAL32)  # MAVLink: set
            gcs.recv("PARAM_VALUE", where=lambda m: m.param_id == ids["fin_ctrl.K"]
                     and abs(m.param_value - 1.75) < 1e-6)
            host.stop()                                        # Zenoh: stop
            m = gcs.m
            for arm in (1.0, 0.0):                             # MAVLink: start, stop
                gcs.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, arm,
                                          0, 0, 0, 0, 0, 0)
                ack = gcs.recv("COMMAND_ACK", where=lambda a: a.command
                               == m.MAV_CMD_COMPONENT_ARM_DISARM)
                assert ack.result == m.MAV_RESULT_ACCEPTED, (arm, ack)
            assert [r["value"] for r in host.params() if r["name"] == "fin_ctrl.K"] == [1.75]
    finally:
        gcs.close()
        daemon.close()
    sets = [source for name, source in calls if name == "set_params"]
    assert sets == ["host", "host", "mavlink"], calls  # Zenoh, the bridge, MAVLink
    assert [name for name, _ in calls if name != "set_params"] == \
        ["start", "stop", "start", "stop"], calls


@pytest.mark.parametrize("bad", [{"seed": -1}, {"seed": True}, {"duration_s": "x"},
                                 {"duration_s": -1}])
def test_a_bad_start_is_refused_by_the_service_alone(tmp_path, bad):
    from auvrig.shared.errors import AuvrigError
    from auvrig.shared.model import load_model
    from auvrig.target.config import DaemonConfig
    from auvrig.target.service import Target

    t = Target(DaemonConfig(log_dir=str(tmp_path / "logs"), realtime_priority=0))
    t.load_spec(load_model("paper-pool"))
    with pytest.raises(AuvrigError):
        t.start(**bad)
    assert t.status()["state"] == "loaded" and t.runs() == []
    t.close()
