import json

import numpy as np
import pytest
import torch

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.hands import GRASP_FORMAT_VERSION, HandGrasp, load_hand, load_sdh, matrix_to_palm_pose


def _grasp(B=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    hand = load_sdh()
    x = torch.randn(B, hand.state_dim, generator=g, dtype=torch.float64)
    x[:, 9:] = hand.lower + (hand.upper - hand.lower) * torch.rand(B, hand.n_act, generator=g, dtype=torch.float64)
    c = torch.randn(B, 3, 3, generator=g, dtype=torch.float64)
    n = torch.nn.functional.normalize(torch.randn(B, 3, 3, generator=g, dtype=torch.float64), dim=-1)
    return hand, x, HandGrasp.from_state(hand, x, c, n, np.linspace(0.01, 0.02, B), object="box", made_by="test")


def test_pack_and_split_are_inverse():
    hand, x, _ = _grasp(4)
    T, q = hand.split_state(x)
    assert T.shape == (4, 4, 4) and q.shape == (4, 7)
    x2 = hand.pack_state(T, q)
    T2, q2 = hand.split_state(x2)  # the 6-D rotation is re-normalised, the pose is the same
    assert torch.allclose(T2, T, atol=1e-12) and torch.equal(q2, q)
    assert torch.allclose(x2[:, 3:9], matrix_to_palm_pose(T)[:, 3:9])
    with pytest.raises(Exception, match="16"):
        hand.split_state(x[:, :15])


def test_batch_indexing_and_state_round_trip():
    hand, x, g = _grasp(3)
    assert len(g) == 3 and len(g[1]) == 1 and len(g[0:2]) == 2
    assert torch.equal(g[1].T_world_palm[0], g.T_world_palm[1])
    assert torch.equal(g.state(hand), x)  # the optimiser's own parameterisation is kept
    with pytest.raises(IndexError):
        g[3]


def test_concat_of_the_pieces_is_the_batch():
    hand, x, g = _grasp(3)
    again = HandGrasp.concat([g[0], g[1:3]])
    for f in ("T_world_palm", "q", "contacts", "normals", "quality", "packed"):
        assert torch.equal(getattr(again, f), getattr(g, f)), f
    assert again.object == "box" and HandGrasp.concat([g[0]], made_by="library").made_by == "library"
    with pytest.raises(InvalidArgumentError, match="at least one"):
        HandGrasp.concat([])
    other = HandGrasp("other", g.joint_names, g.T_world_palm[:1], g.q[:1], g.contacts[:1], g.normals[:1],
                      g.quality[:1])
    with pytest.raises(InvalidArgumentError, match="one hand"):
        HandGrasp.concat([g[0], other])


def test_save_load_round_trip(tmp_path):
    hand, _, g = _grasp(2)
    path = g[1].save(tmp_path / "grasp.json")
    rec = json.loads(path.read_text())
    assert rec["format_version"] == GRASP_FORMAT_VERSION and rec["hand"] == "sdh" and rec["object"] == "box"
    h = HandGrasp.load(path)
    assert h.hand == "sdh" and h.joint_names == hand.actuated and h.object == "box" and h.made_by == "test"
    for a, b in ((h.T_world_palm, g.T_world_palm[1:]), (h.q, g.q[1:]), (h.contacts, g.contacts[1:]),
                 (h.normals, g.normals[1:]), (h.quality, g.quality[1:])):
        assert torch.allclose(a, b, atol=1e-15)
    T, q = hand.split_state(h.state(hand))  # loaded: packed from T and q, the same pose
    assert torch.allclose(T, g.T_world_palm[1:], atol=1e-12) and torch.allclose(q, g.q[1:])


def test_reads_the_unversioned_format(tmp_path):
    hand = load_sdh()
    T = torch.eye(4, dtype=torch.float64)
    T[:3, 3] = torch.tensor([0.1, 0.0, 0.2])
    pose = matrix_to_palm_pose(T[None])[0]
    (tmp_path / "old.json").write_text(json.dumps({"hand": "sdh", "q": [0.5] * 7, "palm_pose_9d": pose.tolist()}))
    g = HandGrasp.load(tmp_path / "old.json")
    assert torch.allclose(g.T_world_palm[0], T) and g.joint_names == hand.actuated and g.contacts.shape == (1, 0, 3)


@pytest.mark.parametrize("content, needle", [
    ("[1, 2, 3]", "JSON object"),
    ('{"hand": "sdh", "q": ["a", 0, 0, 0, 0, 0, 0], "palm_pose_9d": [0, 0, 0, 1, 0, 0, 0, 1, 0]}', "numbers"),
    ('{"hand": "sdh", "q": [0, 0], "palm_pose_9d": [0, 0, 0, 1, 0, 0, 0, 1, 0]}', "shape"),
    ('{"hand": 3}', "hand"),
    (('{"hand": "sdh", "q": [0, 0, 0, 0, 0, 0, 0], "T_world_palm": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], '
      '[0, 0, 0, 1]], "format_version": 1, "actuated_joints": ["a", "b", "c", "d", "e", "f", "g"]}'), "rigid"),
    ('{"format_version": 7, "hand": "sdh"}', "version"),
    ("not json", "cannot read"),
])
def test_bad_files_are_one_clear_error(tmp_path, content, needle):
    (tmp_path / "g.json").write_text(content)
    with pytest.raises(InvalidArgumentError, match=needle):
        HandGrasp.load(tmp_path / "g.json")


def test_another_hands_grasp_is_refused():
    _, _, g = _grasp(1)
    other = HandGrasp("allegro", tuple(f"j{i}" for i in range(16)), g.T_world_palm, torch.zeros(1, 16),
                      g.contacts, g.normals, g.quality)
    with pytest.raises(InvalidArgumentError, match="for hand 'allegro'"):
        other.state(load_sdh())


def test_load_hand_by_name():
    assert load_hand("sdh") is load_sdh() and load_hand() is load_sdh()
    with pytest.raises(InvalidArgumentError, match="available: sdh"):
        load_hand("allegro")
