"""Plain unittest: cd tools/train && ~/venv/bin/python -m unittest discover -s tests -v"""

import contextlib
import io
import os
import shutil
import sys
import tempfile
import unittest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from vigil_train import caps, export, fixtures, synth  # noqa: E402
from vigil_train import loss as L  # noqa: E402
from vigil_train.data import ShardDataset, ShardError, open_shard, to_torch, write_shard  # noqa: E402
from vigil_train.model import VigilNet, geometry  # noqa: E402

torch.set_num_threads(2)
REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", ".."))
RANDOM_FIX = os.path.join(REPO, "services", "model", "tests", "fixtures", "random")
RANDOM_FIX_V2 = os.path.join(REPO, "services", "model", "tests", "fixtures", "random_v2")
RANDOM_FIX_V3 = os.path.join(REPO, "services", "model", "tests", "fixtures", "random_v3")

_CACHE = {}


def samples(n, seed=11):
    key = (n, seed)
    if key not in _CACHE:
        _CACHE[key] = [synth.make_sample(seed, i) for i in range(n)]
    return _CACHE[key]


def batch_of(n, seed=11):
    s = samples(n, seed)
    b = {k: np.stack([x[0][k] for x in s]) for k in caps.INPUT_FIELDS}
    b.update({k: np.stack([x[1][k] for x in s]) for k in caps.TARGET_FIELDS})
    return to_torch(b)


def random_model(seed=7, v2=False, v3=False):
    m = export.randomize(VigilNet(), seed).eval()
    if v2:
        m.sv_chunks, m.decode = 6, "ego_neighbours"
    if v3:
        m.sv_chunks, m.decode, m.monitor_chunks = caps.CHUNKS, "ego_neighbours", 6
    return m


class Shapes(unittest.TestCase):
    def test_output_shapes_and_names(self):
        m = random_model()
        b = batch_of(3)
        with torch.no_grad():
            loc, scale, logits, feats = m(b, return_features=True)
            cl, cs, cg = m.cmp(b, torch.zeros(3, caps.T, 2))
        N, K, T = caps.MODEL_AGENTS, caps.MODES, caps.HORIZON
        self.assertEqual(tuple(loc.shape), (3, N, K, T, 2))
        self.assertEqual(tuple(scale.shape), (3, N, K, T, 2))
        self.assertEqual(tuple(logits.shape), (3, N, K))
        self.assertEqual(tuple(feats.shape), (3, N, 1 + K, caps.HIDDEN))
        self.assertEqual(tuple(cl.shape), (3, N, K, T, 2))
        self.assertTrue(bool((scale > 1e-3).all()))
        for t in (loc, scale, logits, feats, cl, cs, cg):
            self.assertTrue(bool(torch.isfinite(t).all()))
        names = set(m.state_dict())
        for need in ["bb.pos_emb", "bb.node_emb.3.weight", "bb.temporal.attn.q.weight", "bb.aa_nbr.weight",
                     "bb.global.ffn.2.bias", "bb.modes.weight", "bb.modes_norm.bias", "dec.int.norm2.weight",
                     "dec.int_edge.1.weight", "dec.ego_route_edge.0.weight", "dec.sv_fuse.0.weight",
                     "dec.ego_head.2.weight", "dec.sv_conf.2.bias", "dec.ego_fuse_norm.weight"]:
            self.assertIn(need, names)
        sd = m.state_dict()
        self.assertEqual(tuple(sd["dec.ego_fuse.0.weight"].shape), (64, 130))
        self.assertEqual(tuple(sd["dec.sv_head.2.weight"].shape), (20, 64))
        self.assertEqual(tuple(sd["bb.modes.weight"].shape), (384, 64))
        self.assertEqual(tuple(sd["bb.la_edge.0.weight"].shape), (64, 12))
        self.assertEqual(tuple(sd["dec.ego_route_edge.0.weight"].shape), (64, 9))
        self.assertTrue(all(v.dtype == torch.float32 for v in sd.values()))

    def test_fast_path_matches_reference(self):
        """The training path (only live rows, folded attention) equals MODEL.md's reference
        path, for the v1 and the v2 settings, mixed / all-fixed / no teacher forcing."""
        b = batch_of(4)
        geo = geometry(b)
        ego = L.local_gt(b, geo)[:, 0]
        valid = b["agent_mask"] > 0
        for version in ("v1", "v2", "v3"):
            for fixed in (torch.tensor([True, False, True, False]), torch.ones(4, dtype=torch.bool), None):
                m = random_model(v2=version == "v2", v3=version == "v3")
                args = (b,) if fixed is None else (b, ego, fixed)
                with torch.no_grad():
                    ref = m(*args, return_features=True, monitor=True)
                    m.set_fast(True)
                    fast = m(*args, return_features=True, monitor=True)
                self.assertEqual(len(ref), 5)
                for r, f in zip(ref, fast):
                    self.assertLess(float((r - f)[valid].abs().max()), 1e-4, (version, fixed))
            # CMP limited to 6 chunks (the monitor's), fast vs reference.
            with torch.no_grad():
                m.set_fast(False)
                ref = m.cmp_chunks(b, ego, 6)
                m.set_fast(True)
                fast = m.cmp_chunks(b, ego, 6)
            for r, f in zip(ref, fast):
                self.assertLess(float((r - f)[valid].abs().max()), 1e-4, (version, "cmp6"))

    def test_fast_path_gradients_match_reference(self):
        """The training path's gradients (folded attention, skinny-layer backward, the loss on
        the rows in it) equal the reference path's with the same loss, v2 and v3 settings."""
        b = batch_of(4)
        geo = geometry(b)
        ego = L.local_gt(b, geo)[:, 0]
        fixed = torch.tensor([True, False, False, True])
        for version in ("v2", "v3"):
            m = random_model(v2=version == "v2", v3=version == "v3")
            grads = []
            for fast in (False, True):
                m.set_fast(fast)
                m.zero_grad()
                out = m(b, ego, fixed, monitor=version == "v3")
                total, _ = L.loss(out, b, geo, fixed, objective=version, sv_steps=m.sv_steps,
                                  decoded=m.decoded(b), monitor_steps=5 * m.monitor_chunks)
                total.backward()
                grads.append(torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).flatten()
                                        for p in m.parameters()]))
            ref, got = grads
            self.assertEqual(ref.shape, got.shape)
            err = float((ref - got).abs().max()) / float(ref.abs().max())
            self.assertLess(err, 1e-4, version)
            self.assertGreater(float(ref.abs().max()), 0.0)

    def test_v3_monitor_logits_are_cmp_to_3s(self):
        """v3: the monitor logits of a full CMP pass are exactly the logits of CMP limited to 6
        chunks (what `decode_cmp_chunks(6)` outputs), its steps ≤ 30 are the full CMP's
        (causality), and they differ from the 8 s logits; held SVs and the ego get 0."""
        from vigil_train.model import decoded_svs
        b = batch_of(4)
        ego = L.local_gt(b, geometry(b))[:, 0]
        dec = decoded_svs(b, "ego_neighbours") & (b["agent_mask"] > 0)
        for fast in (False, True):
            m = random_model(v3=True).set_fast(fast)
            with torch.no_grad():
                loc, scale, logits, mon = m(b, ego, monitor=True)
                l6, s6, g6 = m.cmp_chunks(b, ego, 6)
            self.assertLess(float((mon - g6)[dec].abs().max()), 1e-5)
            self.assertLess(float((loc[..., :30, :] - l6[..., :30, :])[dec].abs().max()), 1e-5)
            self.assertTrue(torch.equal(scale[..., :30, :][dec], s6[..., :30, :][dec]) or
                            float((scale[..., :30, :] - s6[..., :30, :])[dec].abs().max()) < 1e-5)
            self.assertGreater(float((mon - logits)[dec].abs().max()), 1e-3)
            self.assertTrue(bool((mon[~dec] == 0).all()))

    def test_v2_constant_velocity_svs_and_tail(self):
        """v2: SVs outside aa_index[0] are the CV line (scale 1, logits 0); decoded SVs continue
        their last decoded chunk after step 30 at its scale."""
        from vigil_train.model import decoded_svs
        m = random_model(v2=True).set_fast(True)
        b = batch_of(3)
        with torch.no_grad():
            loc, scale, logits = m(b)
        geo = geometry(b)
        d0 = 5.0 * rot_t_(geo)
        dec = decoded_svs(b, "ego_neighbours")
        valid = b["agent_mask"] > 0
        cv = valid & ~dec
        cv[:, 0] = False
        self.assertGreater(int(cv.sum()), 5)
        u = torch.arange(1, caps.T + 1, dtype=torch.float32).view(1, 1, 1, -1, 1) / 5.0
        want = u * d0.view(*d0.shape[:2], 1, 1, 2)
        self.assertLess(float((loc - want)[cv].abs().max()), 1e-5)
        self.assertTrue(bool((scale[cv] == 1).all()) and bool((logits[cv] == 0).all()))
        dv = dec & valid
        step = (loc[:, :, :, 29] - loc[:, :, :, 24]) / 5.0
        for t in (30, 55, 79):
            ext = loc[:, :, :, 29] + (t - 29) * step
            self.assertLess(float((loc[:, :, :, t] - ext)[dv].abs().max()), 1e-3)
            self.assertTrue(torch.equal(scale[:, :, :, t][dv], scale[:, :, :, 29][dv]))

    def test_batch_independence(self):
        m = random_model()
        b = batch_of(3)
        one = {k: v[1:2] for k, v in b.items()}
        with torch.no_grad():
            full = m(b)
            single = m(one)
        for x, y in zip(full, single):
            self.assertLess(float((x[1:2] - y).abs().max()), 1e-5)


def rot_t_(geo):
    from vigil_train.model import rot_t
    return rot_t(geo["c"], geo["s"], geo["d"])


class Causality(unittest.TestCase):
    def test_cmp_is_temporally_causal(self):
        m = random_model()
        b = batch_of(2)
        geo = geometry(b)
        ego = L.local_gt(b, geo)[:, 0].clone()
        for tau in (10, 37, 60):
            ego2 = ego.clone()
            ego2[:, tau:] += torch.tensor([0.0, 4.0])   # steps tau+1.. change (row t = step t+1)
            with torch.no_grad():
                l1, s1, g1 = m.cmp(b, ego)
                l2, s2, g2 = m.cmp(b, ego2)
            sv = b["agent_mask"][:, 1:] > 0
            a1, a2 = l1[:, 1:][sv], l2[:, 1:][sv]
            # SV outputs up to step tau are unchanged, bit for bit
            self.assertTrue(torch.equal(a1[:, :, :tau], a2[:, :, :tau]), f"tau={tau}")
            self.assertTrue(torch.equal(s1[:, 1:][sv][:, :, :tau], s2[:, 1:][sv][:, :, :tau]))
            # ... and change afterwards
            self.assertGreater(float((a1[:, :, tau:] - a2[:, :, tau:]).abs().max()), 1e-6, f"tau={tau}")
            # the ego rollout is the fixed one, scale 1, logits 0
            self.assertTrue(torch.equal(l2[:, 0], ego2.unsqueeze(1).expand(-1, caps.MODES, -1, -1)))
            self.assertTrue(bool((s2[:, 0] == 1).all()) and bool((g2[:, 0] == 0).all()))

    def test_mpp_sv_depends_on_ego_rollout(self):
        # CMP with a different ego changes SV predictions (the SVs condition on the ego)
        m = random_model()
        b = batch_of(2)
        with torch.no_grad():
            a = m.cmp(b, torch.zeros(2, caps.T, 2))[0]
            c = m.cmp(b, torch.cumsum(torch.full((2, caps.T, 2), 1.0), 1))[0]
        sv = b["agent_mask"][:, 1:] > 0
        self.assertGreater(float((a[:, 1:][sv] - c[:, 1:][sv]).abs().max()), 1e-4)


class Loss(unittest.TestCase):
    def test_loss_finite_and_teacher_forcing_blocks_ego_gradients(self):
        m = random_model().train().set_fast(True)
        b = batch_of(4)
        geo = geometry(b)
        ego = L.local_gt(b, geo)[:, 0]
        fixed = torch.ones(4, dtype=torch.bool)
        out = m(b, ego, fixed)
        total, parts = L.loss(out, b, geo, fixed)
        self.assertTrue(all(np.isfinite(v) for v in parts.values()), parts)
        total.backward()
        ego_grad = sum(float(p.grad.abs().sum()) for n, p in m.named_parameters()
                       if n.startswith(("dec.ego_head", "dec.ego_conf", "dec.ego_fuse", "dec.ego_route")) and p.grad is not None)
        sv_grad = sum(float(p.grad.abs().sum()) for n, p in m.named_parameters()
                      if n.startswith("dec.sv_head") and p.grad is not None)
        self.assertEqual(ego_grad, 0.0)
        self.assertGreater(sv_grad, 0.0)

    def test_v2_objective(self):
        """v2 loss: SV steps after the SV horizon and undecoded SVs do not count; the ego's
        terms scale with --ego-weight (0 → no gradient into the ego heads)."""
        from vigil_train.model import decoded_svs
        m = random_model(v2=True).train().set_fast(True)
        b = batch_of(4)
        geo = geometry(b)
        dec = decoded_svs(b, m.decode)

        def total(batch, w=1.0):
            g = geometry(batch)
            out = m(batch)
            return L.loss(out, batch, g, None, objective="v2", sv_steps=m.sv_steps, decoded=dec, ego_weight=w)

        t0, _ = total(b)
        b2 = dict(b)
        b2["fut_xy"] = b["fut_xy"].clone()
        b2["fut_xy"][:, 1:, 30:] += 7.0                 # SV future after 3 s
        undec = (~dec) & (b["agent_mask"] > 0)
        undec[:, 0] = False
        b2["fut_xy"][undec] += 3.0                        # every step of undecoded SVs
        t1, _ = total(b2)
        self.assertAlmostEqual(float(t0.detach()), float(t1.detach()), places=4)
        b3 = dict(b)
        b3["fut_xy"] = b["fut_xy"].clone()
        b3["fut_xy"][:, 0, 50:] += 5.0                    # the ego is scored over 8 s
        self.assertNotAlmostEqual(float(t0.detach()), float(total(b3)[0].detach()), places=3)
        # (the ego's head also reaches the SV terms through the interaction in MPP; its
        # confidence head reaches nothing but the ego's own terms)
        for w, want_zero in ((0.0, True), (1.0, False)):
            m.zero_grad()
            total(b, w)[0].backward()
            g = sum(float(p.grad.abs().sum()) for n, p in m.named_parameters()
                    if n.startswith("dec.ego_conf") and p.grad is not None)
            self.assertEqual(g == 0.0, want_zero, (w, g))

    def test_v3_objective(self):
        """v3 loss: the SVs are scored over 8 s; the monitor terms only over their first 3 s;
        they train dec.sv_conf through the monitor logits."""
        from vigil_train.model import decoded_svs
        m = random_model(v3=True).train().set_fast(True)
        b = batch_of(4)
        dec = decoded_svs(b, m.decode)

        def total(batch):
            g = geometry(batch)
            out = m(batch, monitor=True)
            return L.loss(out, batch, g, None, objective="v3", sv_steps=m.sv_steps, decoded=dec,
                          monitor_steps=5 * m.monitor_chunks)

        t0, p0 = total(b)
        self.assertIn("mon_reg", p0)
        self.assertGreater(p0["mon_conf"], 0.0)
        b2 = dict(b)
        b2["fut_xy"] = b["fut_xy"].clone()
        b2["fut_xy"][:, 1:, 30:] += 7.0                  # SV future after 3 s
        t1, p1 = total(b2)
        self.assertNotAlmostEqual(float(t0.detach()), float(t1.detach()), places=3)
        self.assertAlmostEqual(p0["mon_reg"], p1["mon_reg"], places=5)
        self.assertAlmostEqual(p0["mon_conf"], p1["mon_conf"], places=5)
        b3 = dict(b)
        b3["fut_xy"] = b["fut_xy"].clone()
        b3["fut_xy"][:, 1:, 10:30] += 2.0                 # SV future within 3 s
        _, p3 = total(b3)
        self.assertNotAlmostEqual(p0["mon_reg"], p3["mon_reg"], places=2)
        self.assertNotAlmostEqual(p0["mon_conf"], p3["mon_conf"], places=6)
        # The monitor's confidence term alone reaches dec.sv_conf.
        g = geometry(b)
        loc, scale, _, mon = m(b, monitor=True)
        y = L.local_gt(b, g)
        nll = (torch.log(2 * scale) + (y.unsqueeze(2) - loc).abs() / scale).sum(-1)
        m.zero_grad()
        ws = b["agent_mask"] * dec.to(torch.float32)
        lm, _ = L._monitor_terms(mon, loc, nll, y, b["fut_valid"], ws, 30)
        lm.backward()
        gc = sum(float(p.grad.abs().sum()) for n, p in m.named_parameters()
                 if n.startswith("dec.sv_conf") and p.grad is not None)
        self.assertGreater(gc, 0.0)
        with self.assertRaises(ValueError):
            L.loss(m(b), b, g, None, objective="v3", sv_steps=m.sv_steps, decoded=dec, monitor_steps=30)

    def test_teacher_mask(self):
        b = batch_of(8)
        f = L.teacher_mask(b, 0.5, torch.Generator().manual_seed(0))
        self.assertEqual(int(f.sum()), 4)

    def test_tiny_overfit(self):
        torch.manual_seed(0)
        m = VigilNet().set_fast(True).train()
        b = batch_of(16, seed=5)
        geo = geometry(b)
        ego = L.local_gt(b, geo)[:, 0]
        gen = torch.Generator().manual_seed(0)
        opt = torch.optim.Adam(m.parameters(), lr=3e-3)
        losses = []
        for _ in range(40):
            fixed = L.teacher_mask(b, 0.5, gen)
            total, parts = L.loss(m(b, ego, fixed), b, geo, fixed)
            opt.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(m.parameters(), 5.0)
            opt.step()
            losses.append(parts["loss"])
        first, last = np.mean(losses[:3]), np.mean(losses[-3:])
        self.assertLess(last, first - 0.5 * abs(first) if first > 0 else first - 1.0, losses)


class Data(unittest.TestCase):
    def test_shard_round_trip_and_errors(self):
        s = samples(5)
        with tempfile.TemporaryDirectory() as d:
            write_shard(os.path.join(d, "shard_00000.safetensors"), s[:3])
            write_shard(os.path.join(d, "shard_00001.safetensors"), s[3:])
            for in_ram in (True, False):
                ds = ShardDataset(d, in_ram=in_ram)
                self.assertEqual(len(ds), 5)
                got = ds.batch([4, 0, 3])
                for j, i in enumerate([4, 0, 3]):
                    for k in caps.INPUT_FIELDS:
                        np.testing.assert_array_equal(got[k][j], s[i][0][k])
                    np.testing.assert_array_equal(got["fut_xy"][j], s[i][1]["fut_xy"])
                    np.testing.assert_array_equal(got["meta"][j], s[i][2])
            from safetensors.numpy import save_file
            bad = os.path.join(d, "bad.safetensors")
            arr = {k: v for k, v in open_shard(os.path.join(d, "shard_00000.safetensors")).items()}
            arr = {k: np.ascontiguousarray(v) for k, v in arr.items()}
            arr["origin"] = np.zeros((3, 3), np.float32)
            save_file(arr, bad)
            with self.assertRaises(ShardError) as e:
                open_shard(bad)
            self.assertIn("`origin`", str(e.exception))

    def test_shards_record_their_feature_rules(self):
        from vigil_train import train
        s = samples(4)
        with tempfile.TemporaryDirectory() as d:
            a, b, c = (os.path.join(d, x) for x in "abc")
            for x in (a, b, c):
                os.makedirs(x)
            write_shard(os.path.join(a, "shard_00000.safetensors"), s[:2], features="v2")
            write_shard(os.path.join(a, "shard_00001.safetensors"), s[2:], features="v2")
            write_shard(os.path.join(b, "shard_00000.safetensors"), s[:2], features="v1")
            write_shard(os.path.join(c, "shard_00000.safetensors"), s[:2])
            self.assertEqual(ShardDataset(a).features, "v2")
            self.assertIsNone(ShardDataset(c).features)
            with self.assertRaises(ShardError):
                ShardDataset([a, b])
            self.assertEqual(train.resolve_features(ShardDataset(a), ShardDataset(c), None), "v2")
            self.assertEqual(train.resolve_features(ShardDataset(c), ShardDataset(c), None), "v1")
            self.assertEqual(train.resolve_features(ShardDataset(c), ShardDataset(c), "v2"), "v2")
            for tr, va, given in ((a, b, None), (a, c, "v1")):
                with self.assertRaises(SystemExit):
                    train.resolve_features(ShardDataset(tr), ShardDataset(va), given)

    def test_synthetic_samples_are_plausible(self):
        for inp, tgt, meta in samples(6):
            na = int(inp["num_agents"])
            self.assertGreaterEqual(na, 1)
            self.assertTrue(np.all(inp["agent_mask"][:na] == 1) and np.all(inp["agent_mask"][na:] == 0))
            self.assertTrue(np.all(inp["agent_valid"][:na, -1] == 1))
            np.testing.assert_allclose(inp["agent_xy"][0, -1], 0.0, atol=1e-4)
            self.assertTrue(np.all(inp["aa_index"][:na] < na))
            # the ego moves roughly along its heading
            d = tgt["fut_xy"][0, 9] - inp["agent_xy"][0, -1]
            if np.hypot(*d) > 1.0:
                yaw = inp["agent_yaw"][0]
                self.assertGreater(np.cos(yaw) * d[0] + np.sin(yaw) * d[1], 0.5 * np.hypot(*d))


class ExportAndFixtures(unittest.TestCase):
    def test_export_round_trip(self):
        m = random_model(3)
        with tempfile.TemporaryDirectory() as d:
            cfg = export.export(m, d, {"samples": 0})
            self.assertEqual(cfg["agents"], 33)
            m2 = export.load_exported(d)
        for (k, v), (k2, v2) in zip(m.state_dict().items(), m2.state_dict().items()):
            self.assertEqual(k, k2)
            self.assertTrue(torch.equal(v, v2))

    def test_committed_random_fixtures_reproduce(self):
        """The committed fixtures (v1 and v2) come from this code: a change to the model shows
        here."""
        from safetensors.numpy import load_file
        for d, version in ((RANDOM_FIX, 1), (RANDOM_FIX_V2, 2), (RANDOM_FIX_V3, 3)):
            path = os.path.join(d, "parity.safetensors")
            m = export.load_exported(d)
            self.assertEqual(export.settings_json(m, m.features_rules)["version"], version)
            f = load_file(path)
            ref = fixtures.reference(m, [{k: f[k][i] for k in caps.INPUT_FIELDS} for i in range(len(f["origin"]))],
                                     f["ego_rollout"], cmp6=version == 3)
            self.assertEqual("cmp6_logits" in ref, version == 3)
            mask = f["agent_mask"] > 0
            for k, v in ref.items():
                self.assertLess(float(np.abs(v - f[k])[mask].max()), 1e-5, (d, k))

    def test_export_settings_round_trip(self):
        m = random_model(3, v2=True)
        with tempfile.TemporaryDirectory() as d:
            cfg = export.export(m, d, {"samples": 0})
            self.assertEqual((cfg["version"], cfg["sv_chunks"], cfg["decode"]), (2, 6, "ego_neighbours"))
            m2 = export.load_exported(d)
        self.assertEqual(m2.settings(), m.settings())
        with tempfile.TemporaryDirectory() as d:
            cfg = export.export(random_model(3), d, {"samples": 0})
            self.assertEqual(cfg["version"], 1)
            self.assertNotIn("sv_chunks", cfg)
            self.assertNotIn("features", cfg)
        m = random_model(3, v3=True)
        with tempfile.TemporaryDirectory() as d:
            # An absolute path of the training machine (built here, not written out).
            absolute = os.path.join(os.sep, "abs", "where", "data", "train")
            cfg = export.export(m, d, {"samples": 0, "data": [absolute]}, "v2")
            self.assertEqual((cfg["version"], cfg["monitor_chunks"], cfg["decode"], cfg["features"]),
                             (3, 6, "ego_neighbours", "v2"))
            self.assertNotIn("sv_chunks", cfg)          # 16, the default
            self.assertEqual(cfg["train"]["data"], ["data/train"])
            m2 = export.load_exported(d)
            with open(os.path.join(d, "model.json")) as f:
                self.assertNotIn(os.path.join(os.sep, "abs"), f.read())
        self.assertEqual((m2.settings(), m2.features_rules), (m.settings(), "v2"))
        self.assertEqual(export.portable(os.path.join(os.getcwd(), "x", "y")), os.path.join("x", "y"))


class Training(unittest.TestCase):
    def test_resume_continues_the_run_exactly(self):
        """Two epochs in one go equal one epoch, a stop, and --resume (model, optimiser,
        schedule, RNG), for the v2 trainer — also when the stopped run is first snapshotted
        (`vigil_train.snapshot`, what is committed) and resumed elsewhere from the snapshot."""
        from vigil_train import snapshot, train
        s = samples(12)
        with tempfile.TemporaryDirectory() as d:
            data = os.path.join(d, "data")
            os.makedirs(data)
            write_shard(os.path.join(data, "shard_00000.safetensors"), s)
            common = ["--data", data, "--val", data, "--batch", "6", "--warmup", "2", "--no-progress",
                      "--threads", "1", "--val-limit", "6"]
            with contextlib.redirect_stdout(io.StringIO()):
                train.main(common + ["--epochs", "2", "--out", os.path.join(d, "a")])
                train.main(common + ["--epochs", "2", "--max-epochs-now", "1", "--out", os.path.join(d, "b")])
                snapshot.main(["--run", os.path.join(d, "b"), "--out", os.path.join(d, "snap")])
                os.makedirs(os.path.join(d, "c"))
                for f in ("last.pt", "best.pt", "metrics.json"):
                    shutil.copyfile(os.path.join(d, "snap", f), os.path.join(d, "c", f))
                train.main(common + ["--epochs", "2", "--resume", "--out", os.path.join(d, "b")])
                train.main(common + ["--epochs", "2", "--resume", "--out", os.path.join(d, "c")])
            with open(os.path.join(d, "snap", "last.pt"), "rb") as f:
                self.assertNotIn(d.encode(), f.read(), "an absolute path in the snapshot")
            best = torch.load(os.path.join(d, "snap", "best.pt"), weights_only=False)
            self.assertNotIn("opt", best)
            a = torch.load(os.path.join(d, "a", "last.pt"), weights_only=False)
            for run in ("b", "c"):
                b = torch.load(os.path.join(d, run, "last.pt"), weights_only=False)
                self.assertEqual((a["epoch"], a["step"]), (b["epoch"], b["step"]))
                for k, v in a["model"].items():
                    self.assertTrue(torch.equal(v, b["model"][k]), (run, k))


if __name__ == "__main__":
    unittest.main()
