"""Fuzz, part 2: a hostile but legitimate client on the graph's ROS domain (issue 10).

One running lockstep graph (designer, controller, simulator; commands signed, as under ``fliptail up``), and
from this process, seeded and bounded in time:
* parameter requests to all three nodes: names declared, read-only, undeclared and empty; type codes in and out
  of ParameterType (10, 99, 255); NaN, infinities, huge, tiny and wrong-shaped values; partial and inconsistent
  gain sets;
* designer requests from concurrent clients, and with the controller absent;
* torque commands: non-finite, wrong lengths and names, random stamps; a foreign publisher that copies every
  state's stamp; a flood of 10,000 NaN commands in 2 s.
It asserts: every node alive; every refusal with a reason; no refused value changed; no non-finite state
published; no foreign command applied; the loop not starved under the flood (its rate against the calm one is
printed; the issue's 80 % target is measured by ``benchmarks/bench_graph.py --only flood``); the speed back on
target afterwards. It prints tried / refused with a reason / contained / reached the plant.
"""

from __future__ import annotations

import math
import random
import secrets
import threading
import time

import pytest
import rclpy
from graph_helpers import Procs, private_domain
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.serialization import serialize_message
from ros_client import Client
from sensor_msgs.msg import JointState

from fliptail_control.theory.design import design_amplitude
from fliptail_sim import FliptailParameters, wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.worlds import WORLD_PARAMETERS, changed_world

pytestmark = pytest.mark.graph
SEED = 1213
NODES = (wire.SIMULATOR_NODE, wire.CONTROLLER_NODE, wire.DESIGNER_NODE)
MODEL = FliptailParameters()


class Tally:
    def __init__(self) -> None:
        self.tried = self.refused = self.contained = self.accepted = self.reached_plant = 0

    def line(self, what: str) -> str:
        return (f"{what}: tried {self.tried}, refused with a reason {self.refused} (of which contained {self.contained}), "
                f"accepted {self.accepted}, reached the plant {self.reached_plant}")


def random_value(rng: random.Random) -> ParameterValue:
    kind = rng.random()
    v = ParameterValue()
    if kind < 0.08:
        v.type = rng.choice([10, 99, 255, 42])  # not a ParameterType
        v.double_value = 1.0
        return v
    v.type = rng.choice([ParameterType.PARAMETER_DOUBLE] * 5 + [ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_STRING,
                                                                ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                                ParameterType.PARAMETER_NOT_SET])
    if v.type == ParameterType.PARAMETER_DOUBLE:
        v.double_value = rng.choice([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0, -1.0, 1e-3, 0.3, 2.0, 1e9,
                                     rng.gauss(0, 10)])
    elif v.type == ParameterType.PARAMETER_INTEGER:
        v.integer_value = rng.choice([-1, 0, 2**62, -(2**62), 7, 1000])
    elif v.type == ParameterType.PARAMETER_STRING:
        v.string_value = rng.choice(["", "fast", "nonlinear", "realtime", "x" * 1000, "amplitude", "events", "\x00"])
    elif v.type == ParameterType.PARAMETER_BOOL:
        v.bool_value = rng.random() < 0.5
    elif v.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        v.double_array_value = [rng.choice([math.nan, 1.0, 0.0, -1e308]) for _ in range(rng.choice([0, 1, 9, 25, 26]))]
    return v


def fuzz_parameters(client: Client, rng: random.Random, tally: Tally, per_node: int) -> None:
    for node in NODES:
        names = client.declared(node)
        if node == wire.SIMULATOR_NODE:  # the world may change at runtime: world_changes_are_checked() sets it
            names = [n for n in names if n not in WORLD_PARAMETERS]
        originals = client.get(node, names)
        for _ in range(per_node):
            count = rng.choice([1, 1, 1, 2, 3])
            msgs = []
            for _ in range(count):
                name = rng.choice([*names, "", "no_such_parameter", "use_sim_time", "n", " ", "a.b"])
                msgs.append(ParameterMsg(name=name, value=random_value(rng)))
            atomic = rng.random() < 0.5
            asked = [m.name for m in msgs if m.name in names]
            before = client.get(node, asked) if asked else {}
            if atomic:
                res = client.call(node, SetParametersAtomically, "set_parameters_atomically",
                                  SetParametersAtomically.Request(parameters=msgs))
                results = [res.result] * len(msgs)
            else:
                res = client.call(node, SetParameters, "set_parameters", SetParameters.Request(parameters=msgs))
                results = list(res.results)
            after = client.get(node, asked) if asked else {}
            # a name twice in one request (set_parameters sets each in turn): one refused, another accepted
            accepted = {m.name for m, r in zip(msgs, results, strict=True) if r.successful}
            for m, r in zip(msgs, results, strict=True):
                tally.tried += 1
                if r.successful:
                    tally.accepted += 1
                    continue
                assert r.reason.strip(), f"{node}: {m.name!r} refused without a reason"
                tally.refused += 1
                tally.contained += "malformed request" in r.reason or "not a ParameterType" in r.reason
                if m.name in before and m.name not in accepted:
                    same = before[m.name] == after[m.name] or (isinstance(before[m.name], float) and math.isnan(before[m.name])
                                                               and math.isnan(after[m.name]))  # type: ignore[arg-type]
                    assert same, f"{node}: refused {m.name!r} but it changed from {before[m.name]!r} to {after[m.name]!r}"
        # put back what was accepted (a hostile client's valid changes are the user's to undo)
        current = client.get(node, names)
        changed = [n for n in names if current[n] != originals[n]]
        if changed:
            msgs = [rclpy.parameter.Parameter(n, value=originals[n]).to_parameter_msg() for n in changed]
            client.call(node, SetParameters, "set_parameters", SetParameters.Request(parameters=msgs))


def fuzz_gain_sets(client: Client, rng: random.Random, tally: Tally, count: int) -> None:
    """Partial and inconsistent gain sets straight to the controller: each refused, naming a gain."""
    gains = ["inertia", "stiffness_skew", "actuation", "v_o", "k_c", "rho_o", "omega", "eta", "r_dagger"]
    current = client.get(wire.CONTROLLER_NODE, gains)
    for _ in range(count):
        chosen = rng.sample(gains, rng.randint(1, 4))
        msgs = []
        for g in chosen:
            value = current[g]
            if isinstance(value, list):
                value = [x * rng.choice([1.0001, -1.0, 1e300, 0.0]) for x in value]
            else:
                value = float(value) * rng.choice([1.01, -1.0, 0.5, 1e3]) + rng.choice([0.0, 1e-3])  # type: ignore[arg-type]
            msgs.append(rclpy.parameter.Parameter(g, value=value).to_parameter_msg())
        res = client.call(wire.CONTROLLER_NODE, SetParametersAtomically, "set_parameters_atomically",
                          SetParametersAtomically.Request(parameters=msgs))
        tally.tried += 1
        if res.result.successful:  # a consistent set (η alone, say, is law (12)'s for any η in range): the new law
            tally.accepted += 1
            current = client.get(wire.CONTROLLER_NODE, gains)
        else:
            assert any(g in res.result.reason for g in chosen), res.result.reason  # the refusal names the gain
            tally.refused += 1
            assert client.get(wire.CONTROLLER_NODE, gains) == current  # nothing refused changed the law


def identified_gain_sets(client: Client, tally: Tally) -> None:
    """Gains for a world as identified: accepted when ``gains_body`` names the body they are law (12)'s for inside
    the identification ranges; refused (the law unchanged) when they name another body, or one outside the ranges."""
    def push(design, named) -> tuple[bool, str]:
        values = {k: v for k, v in design.gains().as_parameters().items() if k != "n"}
        values["gains_body"] = [float(getattr(named, k)) for k in ("m_o", "mu_n", "mu_t", "kappa")]
        msgs = [rclpy.parameter.Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        res = client.call(wire.CONTROLLER_NODE, SetParametersAtomically, "set_parameters_atomically",
                          SetParametersAtomically.Request(parameters=msgs))
        tally.tried += 1
        return res.result.successful, res.result.reason

    names = ["v_o", "omega", "inertia", "gains_body"]
    before = client.get(wire.CONTROLLER_NODE, names)
    world = changed_world(MODEL, {"mu_n": 0.65, "kappa": 4.0, "m_o": 0.045})
    other = changed_world(MODEL, {"mu_n": 0.6})
    far = changed_world(MODEL, {"kappa": 40.0})  # 8 × the model's: outside the identification ranges
    for design, named, words in ((design_amplitude(world, 0.3), other, "not the body's"),
                                 (design_amplitude(far, 0.3), far, "outside the identification range")):
        ok, why = push(design, named)
        assert not ok and words in why, why
        tally.refused += 1
        assert client.get(wire.CONTROLLER_NODE, names) == before
    ok, why = push(design_amplitude(world, 0.3), world)
    assert ok, why
    tally.accepted += 1
    ok, why = push(design_amplitude(MODEL, 0.3), MODEL)  # back to the model's design
    assert ok, why
    assert client.get(wire.CONTROLLER_NODE, names) == before


def world_changes_are_checked(client: Client, tally: Tally) -> None:
    """The simulator's world parameters at runtime: out-of-range and non-finite values refused, the world unchanged;
    a change in range in force, and put back."""
    before = client.get(wire.SIMULATOR_NODE, list(WORLD_PARAMETERS))
    for name, value in (("mu_n", -1.0), ("mu_n", math.nan), ("kappa", 1e9), ("m_o", 0.0), ("mu_t", math.inf)):
        res = client.call(wire.SIMULATOR_NODE, SetParameters, "set_parameters", SetParameters.Request(
            parameters=[rclpy.parameter.Parameter(name, value=value).to_parameter_msg()]))
        tally.tried += 1
        assert not res.results[0].successful and res.results[0].reason.strip(), (name, value)
        tally.refused += 1
        after = client.get(wire.SIMULATOR_NODE, list(WORLD_PARAMETERS))
        assert after == before or all(after[k] == before[k] for k in before), (name, value, after)
    for value in (0.45, before["mu_n"]):
        res = client.call(wire.SIMULATOR_NODE, SetParameters, "set_parameters", SetParameters.Request(
            parameters=[rclpy.parameter.Parameter("mu_n", value=value).to_parameter_msg()]))
        tally.tried += 1
        assert res.results[0].successful, res.results[0].reason
        tally.accepted += 1
        end = time.monotonic() + 10
        while sim_values(client).get("world", {}).get("mu_n") != value and time.monotonic() < end:
            time.sleep(0.05)
        assert sim_values(client)["world"]["mu_n"] == value


def fuzz_commands(client: Client, rng: random.Random, tally: Tally, publisher, seconds: float) -> None:
    """Malformed commands and a foreign publisher copying every state's stamp, with plausible torques."""
    end = time.monotonic() + seconds
    seen = 0
    while time.monotonic() < end:
        states = client.states[-5:]
        for s in states:
            if wire.ns_from_stamp(s.header.stamp) <= seen:
                continue
            seen = wire.ns_from_stamp(s.header.stamp)
            m = JointState()
            m.header.stamp = s.header.stamp
            m.name = list(s.name)
            m.effort = [rng.uniform(-0.4, 0.4) for _ in s.name]  # within the torque limit: it would drive the state off
            m.header.frame_id = rng.choice(["", "hmac-sha256:" + secrets.token_hex(16), s.header.frame_id])
            publisher.publish(m)
            tally.tried += 1
        bad = JointState()
        bad.header.stamp = rc.stamp_from_ns(rng.randrange(0, 10**12))
        kind = rng.randrange(4)
        bad.effort = ([math.nan] * 5, [0.0] * rng.choice([0, 3, 6]), [math.inf, 0.0, 0.0, 0.0, 0.0], [0.1] * 5)[kind]
        if kind == 3:
            bad.name = ["a", "b", "c", "d", "e"]
        publisher.publish(bad)
        tally.tried += 1
        time.sleep(0.002)


def sim_values(client: Client) -> dict:
    """The simulator's latched status, read through a fresh subscription."""
    from fliptail_control.ros.graph_client import Latest

    latest = Latest(client.node, wire.SIM_STATUS)
    end = time.monotonic() + 5.0
    while latest.msg is None and time.monotonic() < end:
        time.sleep(0.01)
    return latest.values()


def controller_answered(client: Client) -> int:
    from fliptail_control.ros.graph_client import DiagnosticsListener

    diag = DiagnosticsListener(client.node)
    end = time.monotonic() + 5.0
    while "fliptail: controller" not in diag.entries and time.monotonic() < end:
        time.sleep(0.01)
    return int(diag.entries["fliptail: controller"]["values"]["answered"])


def foreign_hold_is_reported_and_released(client: Client) -> None:
    """Issue 22, item 6: a hold nobody moves on is a WARN on /diagnostics while it lasts, shown in the status, and
    released after hold_timeout (2 s here), counted."""
    from fliptail_control.ros.graph_client import DiagnosticsListener, Latest

    diag = DiagnosticsListener(client.node)
    status = Latest(client.node, wire.SIM_STATUS)  # one reader, polled: every status as it comes

    def wait(cond, seconds: float) -> bool:
        end = time.monotonic() + seconds
        while not cond() and time.monotonic() < end:
            time.sleep(0.02)
        return bool(cond())

    assert wait(lambda: status.msg is not None and not status.values().get("held"), 10), status.values()  # the last hold went
    before = status.values()
    hold = round(float(before["sim_time"]) + 3.0, 3)  # ahead of the status, which lags the loop by up to a period of it
    client.call(wire.SIMULATOR_NODE, SetParameters, "set_parameters", SetParameters.Request(
        parameters=[rclpy.parameter.Parameter("hold_at", value=hold).to_parameter_msg()]))
    assert wait(lambda: bool(status.values().get("held")) and float(status.values().get("held_for", 0)) > 1.1
                and float(status.values()["sim_time"]) == pytest.approx(hold, abs=0.01), 15), status.values()
    during = status.values()
    assert wait(lambda: "held at" in diag.entries.get("fliptail: simulator", {}).get("message", ""), 3), diag.entries
    entry = diag.entries["fliptail: simulator"]
    assert entry["level"] == "WARN" and "released after hold_timeout 2 s" in entry["message"], entry
    assert during["sim_time"] == pytest.approx(hold, abs=0.01)
    assert wait(lambda: float(status.values()["sim_time"]) > hold + 0.1, 10), status.values()
    assert int(status.values()["hold_timeouts"]) >= 1 + int(before["hold_timeouts"]), status.values()


def designer_combinations(client: Client, rng: random.Random, count: int) -> Tally:
    """Combinations of strategy, α, η, κ_eff and target, set atomically: each accepted one is swum for a while; the
    run's end asserts that none left the envelope."""
    choices = {"strategy": ["amplitude", "stiffness"], "alpha": [0.6, 1.25, 3.0, 6.0, 10.0], "eta": [0.0, 2.0, 30.0, 100.0],
               "target_kappa_eff": [0.0, 1.0, 5.0, 20.0], "target_speed": [0.05, 0.26, 0.35, 0.8]}
    tally = Tally()
    originals = client.get(wire.DESIGNER_NODE, ["strategy", "alpha", "eta"])
    for _ in range(count):
        keys = rng.sample(sorted(choices), rng.randint(2, 4))
        msgs = [rclpy.parameter.Parameter(k, value=rng.choice(choices[k])).to_parameter_msg() for k in keys]
        res = client.call(wire.DESIGNER_NODE, SetParametersAtomically, "set_parameters_atomically",
                          SetParametersAtomically.Request(parameters=msgs), timeout=60.0)
        tally.tried += 1
        if res.result.successful:
            tally.accepted += 1
            time.sleep(1.0)
            assert sim_values(client)["failure"] == "", (keys, sim_values(client)["failure"])
        else:
            assert res.result.reason.strip()
            tally.refused += 1
    # put back what was accepted (η = 0, say, is safe but does not regulate the amplitude: the speed would stay off)
    back = [rclpy.parameter.Parameter(k, value=v).to_parameter_msg() for k, v in originals.items()]
    back.append(rclpy.parameter.Parameter("target_speed", value=0.3).to_parameter_msg())
    res = client.call(wire.DESIGNER_NODE, SetParametersAtomically, "set_parameters_atomically",
                      SetParametersAtomically.Request(parameters=back), timeout=60.0)
    assert res.result.successful, res.result.reason
    return tally


@pytest.fixture
def graph():
    p = Procs(private_domain())
    p.env[wire.COMMAND_KEY_ENV] = secrets.token_hex(16)
    p.node("designer", "fliptail_control.ros.designer_node")
    p.node("controller", "fliptail_control.ros.controller_node", "gains_wait_timeout:=0.5")
    p.node("simulator", "fliptail_sim.ros.simulator_node", "duration:=0.0", "lockstep_command_timeout:=0.3", "hold_timeout:=2.0",
           "status_period:=0.2")
    p.wait_sim_time(5.0)
    client = Client(p.domain)
    yield p, client
    client.close()
    p.close()


def test_a_hostile_client_changes_nothing_it_should_not(graph, capsys):
    procs, client = graph
    rng = random.Random(SEED)
    params, gains, commands = Tally(), Tally(), Tally()
    fuzz_parameters(client, rng, params, per_node=170)
    fuzz_gain_sets(client, rng, gains, count=60)
    identified_gain_sets(client, gains)
    world_changes_are_checked(client, params)
    # the reader counts t = 0 waits for are writable until t = 0 only (fliptail up sets them with the start's release)
    before = client.get(wire.SIMULATOR_NODE, ["wait_for_subscribers"])
    res = client.call(wire.SIMULATOR_NODE, SetParameters, "set_parameters", SetParameters.Request(
        parameters=[rclpy.parameter.Parameter("wait_for_subscribers", value=3).to_parameter_msg()]))
    assert not res.results[0].successful and "only before t = 0" in res.results[0].reason, res.results[0].reason
    assert client.get(wire.SIMULATOR_NODE, ["wait_for_subscribers"]) == before
    # commands: foreign copies of every state, malformed ones; then a flood
    pub = client.node.create_publisher(JointState, wire.TORQUE_COMMAND, rc.STREAM_QOS)
    end = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.05)
    fuzz_commands(client, rng, commands, pub, seconds=3.0)
    t0, s0 = time.monotonic(), sim_values(client)
    time.sleep(2.0)
    t1, s1 = time.monotonic(), sim_values(client)
    calm = (s1["steps"] - s0["steps"]) / (t1 - t0)
    flood = JointState()
    flood.effort = [math.nan] * 5
    burst = []  # serialized beforehand: on two cores the flood's own publishing would otherwise be what slows the loop
    for k in range(10_000):
        flood.header.stamp = rc.stamp_from_ns(k)
        burst.append(serialize_message(flood))
    t0, s0 = time.monotonic(), sim_values(client)
    for k, raw in enumerate(burst):  # 10,000 in 2 s
        pub.publish(raw)
        if k % 500 == 499:
            time.sleep(max(0.0, t0 + 0.1 * (k + 1) / 500 - time.monotonic()))
    t1, s1 = time.monotonic(), sim_values(client)
    flooded = (s1["steps"] - s0["steps"]) / (t1 - t0)
    commands.tried += 10_000
    # at a hold nothing moves: every command the simulator applied must be an answer of the controller's (the controller
    # answers a re-sent state twice, the second answer is stale)
    time.sleep(1.0)
    hold = round(float(sim_values(client)["sim_time"]) + 1.0, 3)
    client.call(wire.SIMULATOR_NODE, SetParameters, "set_parameters", SetParameters.Request(
        parameters=[rclpy.parameter.Parameter("hold_at", value=hold).to_parameter_msg()]))
    end = time.monotonic() + 30
    while not sim_values(client).get("held") and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)
    held = sim_values(client)
    answered = controller_answered(client)
    client.call(wire.SIMULATOR_NODE, SetParameters, "set_parameters", SetParameters.Request(
        parameters=[rclpy.parameter.Parameter("hold_at", value=0.0).to_parameter_msg()]))
    assert held.get("held"), held
    commands.refused = held["rejected"] + held["foreign"]
    foreign_hold_is_reported_and_released(client)
    # a controller answer dropped from the simulator's queue under the flood is answered again after a re-send: the
    # simulator applies at most what the controller answered, and a foreign command would push it over
    commands.reached_plant = max(0, held["commands"] - (answered - held["stale"]))
    # concurrent designer requests: every answer success or a reason; the gains in force are the design after
    results: list[tuple[bool, str]] = []

    def requester(seed: int) -> None:
        r = random.Random(seed)
        for _ in range(4):  # the designer answers one at a time, 1-8 s each beside the lockstep run on two cores
            v = r.choice([0.2, 0.25, 0.3, 0.8, -1.0, math.nan, 0.26, 5.0])
            res = client.call(wire.DESIGNER_NODE, SetParameters, "set_parameters", SetParameters.Request(
                parameters=[rclpy.parameter.Parameter("target_speed", value=v).to_parameter_msg()]), timeout=30.0)
            results.append((res.results[0].successful, res.results[0].reason))

    combos = designer_combinations(client, random.Random(SEED + 7), 12)
    threads = [threading.Thread(target=requester, args=(SEED + k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=120)
    designer = Tally()
    designer.tried = len(results)
    designer.accepted = sum(ok for ok, _ in results)
    designer.refused = sum(not ok for ok, _ in results)
    designer.tried += combos.tried
    designer.accepted += combos.accepted
    designer.refused += combos.refused
    assert all(ok or why.strip() for ok, why in results)
    # the controller absent: requests refused with the reason, nothing changed
    procs.procs["controller"].kill()
    procs.procs["controller"].wait(timeout=10)
    target = client.get(wire.DESIGNER_NODE, ["target_speed"])["target_speed"]
    res = client.call(wire.DESIGNER_NODE, SetParameters, "set_parameters", SetParameters.Request(
        parameters=[rclpy.parameter.Parameter("target_speed", value=0.27).to_parameter_msg()]), timeout=30.0)
    designer.tried += 1
    why = res.results[0].reason  # DDS may still list the dead controller's service for a while: then it does not answer
    assert not res.results[0].successful and ("not reachable" in why or "did not answer" in why), why
    designer.refused += 1
    assert client.get(wire.DESIGNER_NODE, ["target_speed"])["target_speed"] == target
    procs.node("controller2", "fliptail_control.ros.controller_node", "gains_wait_timeout:=0.5")
    # back to the default target, once the new controller answers; it also got the design in force from the designer
    end = time.monotonic() + 90
    while True:
        res = client.call(wire.DESIGNER_NODE, SetParameters, "set_parameters", SetParameters.Request(
            parameters=[rclpy.parameter.Parameter("target_speed", value=0.3).to_parameter_msg()]), timeout=60.0)
        if res.results[0].successful or time.monotonic() > end:
            break
        time.sleep(1.0)
    assert res.results[0].successful, "\n".join([res.results[0].reason, procs.log("designer"), procs.log("controller2")])
    t_back = float(sim_values(client)["sim_time"])
    final = procs.wait_sim_time(t_back + 30.0, timeout=300)
    with capsys.disabled():
        for what, t in (("parameter requests", params), ("gain sets", gains), ("torque commands", commands),
                        ("designer requests", designer)):
            print("\n  fuzz " + t.line(what))
        print(f"  fuzz loop rate: {calm:.0f} steps/s calm, {flooded:.0f} steps/s under 10,000 NaN commands in "
              f"{t1 - t0:.1f} s ({flooded / calm:.2f})")
    assert params.tried + gains.tried + commands.tried + designer.tried >= 1000
    for name in ("designer", "simulator", "controller2"):
        assert procs.procs[name].poll() is None, f"the {name} died"
    assert client.non_finite == 0
    assert commands.reached_plant == 0, "a command that was not the controller's was applied"
    # a starvation detector, not a performance target (those are benchmarks): before the fix the flood left 0.007 of the
    # calm rate (17 states in 2 s), with rclpy's throttled logging 0.10; on a quiet machine it keeps about 1.0, and a
    # loaded 2-core CI box has shown 0.51
    assert flooded >= 0.25 * calm, (calm, flooded)
    assert final["failure"] == "" and final["average_speed"] == pytest.approx(0.3, rel=0.01), final
