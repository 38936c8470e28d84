"""The Python package against the levsim programs and the official MCAP reader."""
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

import levsim

ROOT = Path(__file__).resolve().parents[2]
LEVSIM = os.environ.get("LEVSIM_BIN", str(ROOT / "target" / "release" / "levsim"))
EXAMPLE = ROOT / "recordings" / "example-pulse.mcap"


def need(module):
    """An oracle module: skipped locally when missing, a failure under CI=true."""
    if os.environ.get("CI") == "true":
        return __import__(module, fromlist=["_"])
    return pytest.importorskip(module)


def run(*args):
    out = subprocess.run([LEVSIM, *args], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_export_matches_levsim_model_export_exactly(tmp_path):
    f = tmp_path / "model.json"
    run("model", "--export", str(f))
    cli = json.loads(f.read_text())
    m = levsim.Model()
    assert json.loads(m.export_json()) == cli
    e = m.export()
    assert e["phi"].shape == (74, 74) and e["gamma"].shape == (74, 4) and e["c"].shape == (6, 74)
    assert np.array_equal(e["phi"], np.asarray(cli["phi"]))
    assert e["u_bar"] == cli["u_bar"]


def test_analysis_is_levsim_model_json():
    cli = json.loads(run("model", "--json"))
    assert levsim.Model().analysis() == cli


def test_sampled_plant_is_the_exported_phi_gamma_c():
    e = levsim.Model().export()
    p = levsim.Plant("sampled")
    rng = np.random.default_rng(1)
    x = np.zeros(e["phi"].shape[0])
    for _ in range(50):
        z = e["c"] @ x + e["zeta_trim"]
        assert np.allclose(p.zeta(), z, rtol=1e-9, atol=1e-13)
        du = rng.normal(0.0, 0.01, 4)
        p.step(e["u_bar"] + du)
        x = e["phi"] @ x + e["gamma"] @ du


def test_reference_controller_in_process_reproduces_a_lockstep_run_bit_for_bit(tmp_path):
    rec = tmp_path / "run.mcap"
    run("run", "--lockstep", "--duration", "6", "--instance", f"py{os.getpid()}", "--record", str(rec), "--json")
    r = levsim.read_recording(rec, topics=["zeta", "u", "truth"])
    sim = levsim.Plant("sampled").run(levsim.ReferenceController(), 30000)
    assert r["zeta"]["zeta"].shape == (30000, 6)
    assert np.array_equal(sim["zeta"], r["zeta"]["zeta"])
    assert np.array_equal(sim["u"], r["u"]["u"])
    assert np.array_equal(sim["q"], r["truth"]["q"])


def test_read_recording_matches_the_official_mcap_reader():
    mcap_reader = need("mcap.reader")
    ours = levsim.read_recording(EXAMPLE)
    want = {}
    with open(EXAMPLE, "rb") as f:
        for schema, channel, message in mcap_reader.make_reader(f).iter_messages():
            topic = channel.topic.lstrip("/")
            if topic in ours:
                want.setdefault(topic, []).append(json.loads(message.data))
    assert set(want) <= set(ours)
    assert {"zeta", "u", "status"} <= set(want)
    # the channel's own name (with its slash) is the same key
    assert ours["/truth"] is ours["truth"] and "/zeta" in ours
    assert set(levsim.read_recording(EXAMPLE, topics=["/u"])) == {"u"}
    with pytest.raises(ValueError, match="unknown topic"):
        levsim.read_recording(EXAMPLE, topics=["/nope"])
    for topic, msgs in want.items():
        for field in msgs[0]:
            col = np.asarray([m[field] for m in msgs], dtype=float)
            got = ours[topic][field].astype(float)
            assert got.shape == col.shape, (topic, field)
            assert np.array_equal(got, col), (topic, field)


def test_read_recording_of_a_protobuf_recording_matches_the_official_decoder(tmp_path):
    mcap_reader = need("mcap.reader")
    decoder = need("mcap_protobuf.decoder")
    rec = tmp_path / "pb.mcap"
    run("run", "--lockstep", "--duration", "1", "--encoding", "protobuf",
        "--instance", f"pypb{os.getpid()}", "--record", str(rec), "--json")
    ours = levsim.read_recording(rec)
    want = {}
    with open(rec, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        for schema, channel, message, proto in reader.iter_decoded_messages():
            assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
            fields = {d.name: getattr(proto, d.name) for d in proto.DESCRIPTOR.fields}
            want.setdefault(channel.topic.lstrip("/"), []).append(fields)
    assert {"zeta", "u", "truth", "controller", "status"} <= set(want)
    for topic, msgs in want.items():
        assert len(ours[topic]["seq" if topic != "status" else "tick"]) == len(msgs), topic
        for field in msgs[0]:
            col = np.asarray([list(m[field]) if not np.isscalar(m[field]) else m[field] for m in msgs])
            got = ours[topic][field]
            assert got.shape == col.shape, (topic, field)
            assert np.array_equal(got.astype(float), col.astype(float)), (topic, field)


def test_a_truncated_recording_reads_as_far_as_it_is_complete(tmp_path):
    cut = tmp_path / "cut.mcap"
    data = EXAMPLE.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.warns(UserWarning, match="truncated"):
        r = levsim.read_recording(cut, topics=["zeta"])
    n = len(r["zeta"]["seq"])
    assert 0 < n < 30000
    assert np.array_equal(r["zeta"]["seq"], np.arange(n))


def test_a_damaged_recording_raises_unless_its_intact_part_is_asked_for(tmp_path):
    bad = tmp_path / "bad.mcap"
    data = bytearray(EXAMPLE.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside a chunk's compressed records
    bad.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="damaged.*allow_damaged=True"):
        levsim.read_recording(bad)
    with pytest.warns(UserWarning, match="damaged chunk"):
        r = levsim.read_recording(bad, topics=["zeta"], allow_damaged=True)
    n = len(r["zeta"]["seq"])
    assert 0 < n < 30000


def test_bad_configs_raise_value_errors_that_name_the_field():
    with pytest.raises(ValueError, match="electrodes.gap_mm"):
        levsim.Model({"electrodes": {"gap_mm": 1.0}})
    with pytest.raises(ValueError, match="gap_m"):
        levsim.Plant("sampled", config={"electrodes": {"gap_m": -1.0}})
    with pytest.raises(ValueError, match="engine"):
        levsim.Plant("quantum")
    with pytest.raises(ValueError, match="dac_limit_v"):
        levsim.ReferenceController("dac_limit_v = -1.0\n")
    with pytest.raises(OSError):
        levsim.read_recording("/nonexistent/file.mcap")
    with pytest.raises(ValueError, match="shape"):
        levsim.Plant().simulate(np.zeros((3, 5)))


def test_simulate_and_a_python_controller_agree_with_stepping():
    p1, p2 = levsim.Plant("sampled"), levsim.Plant("sampled")
    u = np.full((200, 4), 1.77) + 1e-3 * np.sin(np.arange(800)).reshape(200, 4)
    sim = p1.simulate(u)
    by_hand = [p2.zeta()]
    for row in u:
        by_hand.append(p2.step(row))
    assert np.array_equal(sim["zeta"], np.asarray(by_hand[:-1]))
    p3 = levsim.Plant("sampled")
    out = p3.run(lambda seq, z: u[seq], 200)
    assert np.array_equal(out["zeta"], sim["zeta"])


def test_to_control_gives_state_space_models():
    need("control")
    ss = levsim.Model().to_control()
    assert ss["plant"].nstates == 74 and ss["plant"].dt == 2e-4
    # the unstable poles of the discrete plant are the model's
    poles = np.log(np.asarray(ss["plant"].poles(), dtype=complex)) / 2e-4
    unstable = sorted(p.real for p in poles if p.real > 0)
    assert np.allclose(unstable, sorted(levsim.Model().analysis()["unstable_rad_s"]), rtol=1e-6)


def test_the_lqg_example_designs_a_stabilizing_tilt_controller(tmp_path):
    need("control")
    import sys

    script = ROOT / "python" / "examples" / "lqg.py"
    out = subprocess.run(
        [sys.executable, str(script), "--engine", "sampled", "--seconds", "0.3", "--plot", str(tmp_path / "lqg.png")],
        capture_output=True, text=True, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    radius = {l.split(",")[1].split(":")[0].strip(): float(l.rsplit(":", 1)[1]) for l in out.stdout.splitlines() if l.startswith("closed-loop spectral radius")}
    assert radius["LQG tilt"] < 1.0 and abs(radius["reference"] - 0.9999756) < 1e-7, radius
    # its Python reference controller is the Rust one
    assert float(out.stdout.split("max |Δφ|")[1].split()[0]) < 1e-15


def test_identify_closed_loop_is_levsim_identify(tmp_path):
    """The closed-loop identification from Python is the one `levsim identify --closed-loop`
    writes, field for field, and it finds the model's plant."""
    ctrl = tmp_path / "excite.toml"
    ctrl.write_text(
        "[disturbance]\nstart_s = []\nchannel = []\n\n[excitation]\nenabled = true\n"
        'pattern = "one_at_a_time"\nperiod_samples = 2500\nf_min_hz = 2.0\nf_max_hz = 500.0\n'
        "lines = 20\nperiods = 2\nsettle_periods = 2\nstart_s = 0.2\n"
    )
    rec = tmp_path / "excited.mcap"
    run("run", "--lockstep", "--instance", f"pyid{os.getpid()}", "--controller-config", str(ctrl), "--record", str(rec), "--json")
    out = tmp_path / "id.json"
    run("identify", "--closed-loop", str(rec), "--compare-model", "--fit-max-hz", "100", "-o", str(out))
    cli = json.loads(out.read_text())
    py = levsim.identify_closed_loop([rec], compare_model=True, fit_max_hz=100.0)
    assert py == cli
    assert py["point"] == "decoupled"
    # 0.2 s before the excitation, 3 inputs one at a time × (2 settling + 2 measured periods)
    # of 2500 samples, and the 0.1 s the run goes on after it
    assert py["samples"][0]["samples"] == 1000 + 3 * 4 * 2500 + 500
    reliable = [e for line, e in zip(py["lines"], py["comparison"]["plant"]["line_rel_error"]) if line["reliable"]]
    assert len(reliable) >= len(py["lines"]) // 2
    # a short experiment: the 5 % of the short real-time experiment in tests/closed_loop_id.rs
    # (the long noise-free ones there reach 1 %)
    assert max(reliable) < 0.05
    with pytest.raises(ValueError, match="no excitation"):
        levsim.identify_closed_loop([EXAMPLE])


def test_a_controller_file_steps_in_rust_like_the_reference(tmp_path):
    """`levsim.Controller(file)`: the exported reference (JSON and TOML) commands what the
    reference does; the committed stable design levitates the sampled plant."""
    for name in ("ref.json", "ref.toml"):
        f = tmp_path / name
        run("controller", "export", "--output", str(f))
        a = levsim.Plant("sampled").run(levsim.ReferenceController(), 6000)
        b = levsim.Plant("sampled").run(levsim.Controller(f), 6000)
        assert np.max(np.abs(a["u"] - b["u"])) <= 1e-12
    tuned = levsim.Plant("sampled").run(levsim.Controller(ROOT / "configs" / "controller-tuned-stable.toml"), 30000)
    assert np.max(np.abs(tuned["q"][:, 2])) < 5e-6  # z stays within 5 µm through the pulses


def test_the_hinf_example_designs_controllers_that_levsim_confirms(tmp_path):
    """python/examples/hinf.py with python-control and slycot: the H∞ optimum bounds the
    criterion of every other controller (the reference, the tuned stable design); its written
    H∞ and LQG files stabilize the full sampled plant, `levsim margins` (an independent
    implementation, in Rust) finds the input margin the script computed and an all-outputs
    margin no smaller than the unstructured one, and each flies the carrier engine in lockstep
    without touching, below the reference's peaks."""
    need("control")
    need("slycot")
    import sys

    report = tmp_path / "hinf.json"
    out = subprocess.run(
        [sys.executable, str(ROOT / "python" / "examples" / "hinf.py"), "--out-dir", str(tmp_path),
         "--check", LEVSIM, "--compare", str(ROOT / "configs" / "controller-tuned-stable.toml"),
         "--json", str(report)],
        capture_output=True, text=True, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    r = json.loads(report.read_text())
    for name, value in r["criterion"].items():
        assert value >= r["gamma_opt"], (name, value, r["gamma_opt"])
    reference = json.loads(run("run", "--engine", "carrier", "--lockstep", "--no-record", "--json"))
    for name in ("hinf", "lqg"):
        d = r["designs"][name]
        assert d["radius"] < 1.0
        c = d["check"]
        assert abs(c["input_margin"] - d["input_unstructured"]) < 2e-3, (name, c, d)
        assert c["output_margin"] >= d["output_unstructured"] - 2e-3, (name, c, d)
        assert not c["run"]["touched"]
        for q in ("z_um", "theta_urad", "phi_urad", "x_um", "y_um"):
            assert c["run"][q]["peak"] < reference[q]["peak"], (name, q)
    # balanced truncation to 16 states changes the loop by nothing visible
    assert abs(r["designs"]["hinf"]["input_unstructured"] - r["designs"]["hinf-full"]["input_unstructured"]) < 1e-3
