"""Which robot links touch the object rigidly in PyBullet: all but the contact tips' pads.

A pad's contact is the plant's elastic model, so PyBullet's rigid contact is off for the
link of each contact tip and, where that link has no collision shape (Alex's ``*_anchor``
frames), for the distal link that carries it; every other link keeps it, the distal links of
the fingers without a contact (Alex's ring and pinky) included (``BulletPlant``'s
``distal_link_contacts``). Checked on PyBullet's own contact query with the object moved
onto the links.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.model import erd
from wbqp.model.robot import Robot
from wbqp.plants.bullet import BulletPlant, bullet_options
from wbqp.scenario import Scenario, load_scenario

pytest.importorskip("pybullet")

SIDES = ("Left", "Right")
CONTACT_FINGERS = ("thumb", "index", "middle")  # the hold's six contacts
FREE_FINGERS = ("ring", "pinky")


def _names(plant: BulletPlant, links) -> set[str]:
    p, cid, body = plant._p, plant._cid, plant._robot_id
    return {p.getJointInfo(body, k, physicsClientId=cid)[12].decode() for k in links}


def _touching(plant: BulletPlant, link_name: str) -> tuple[set[str], set[str]]:
    """The object's centre moved onto a link: (links in rigid contact, links overlapping)."""
    p, cid, body, obj = plant._p, plant._cid, plant._robot_id, plant._object_id
    n = p.getNumJoints(body, physicsClientId=cid)
    index = {p.getJointInfo(body, k, physicsClientId=cid)[12].decode(): k for k in range(n)}
    position = p.getLinkState(body, index[link_name], physicsClientId=cid)[0]
    p.resetBasePositionAndOrientation(obj, position, (0, 0, 0, 1), physicsClientId=cid)
    p.performCollisionDetection(physicsClientId=cid)
    contact = {c[3] for c in p.getContactPoints(body, obj, physicsClientId=cid)}
    overlap = {c[3] for c in p.getClosestPoints(body, obj, 0.0, physicsClientId=cid)}
    return _names(plant, contact), _names(plant, overlap)


def _alex_plant(**options) -> BulletPlant:
    if not erd.is_installed():
        pytest.skip("needs example-robot-data")
    scenario = load_scenario("alex_bimanual_hold").for_plant("bullet")
    data = scenario.copied_data()
    data["object"]["position"] = [1.5, 0.0, 0.3]  # away: nothing touches at the start
    data["object"]["radius"] = 0.03  # small enough to sit on a few links of one hand
    scenario = Scenario(scenario.name, scenario.path, data)
    robot = Robot.load("alex_psyonic_hands", load_collision=False)
    return BulletPlant(scenario, robot=robot, **{**bullet_options(scenario), **options})


def test_only_the_contact_tips_distal_links_lose_their_rigid_contact():
    with _alex_plant() as plant:
        pads = {f"{s}_{f}_{k}" for s in SIDES for f in CONTACT_FINGERS for k in ("anchor", "L2")}
        assert _names(plant, plant.pad_links) == pads
        for side in SIDES:
            contact, overlap = _touching(plant, f"{side}_ring_L2")
            free = {f"{side}_{f}_L2" for f in FREE_FINGERS}
            assert free & overlap and free & overlap <= contact  # ring (and pinky) push
            assert not contact & pads
            contact, overlap = _touching(plant, f"{side}_index_L2")
            assert f"{side}_index_L2" in overlap and f"{side}_index_L2" not in contact
            assert f"{side}_index_L1" in contact  # the proximal link is rigid as before


def test_without_distal_link_contacts_no_distal_link_touches():
    with _alex_plant(distal_link_contacts=False) as plant:
        tips = (*CONTACT_FINGERS, *FREE_FINGERS)
        assert {n for n in _names(plant, plant.pad_links) if n.endswith("L2")} == {
            f"{s}_{f}_L2" for s in SIDES for f in tips
        }
        contact, overlap = _touching(plant, "Right_ring_L2")
        assert "Right_ring_L2" in overlap and not {n for n in contact if n.endswith("L2")}


def test_the_planar_pads_are_their_own_links(scenario, robot):
    """The planar robot's pad spheres are links of their own: their parents stay rigid."""
    with BulletPlant(scenario, robot=robot, **bullet_options(scenario)) as plant:
        assert _names(plant, plant.pad_links) == {"tip_1", "tip_2", "tip_3", "tip_4"}
        assert np.all(np.array(plant.pad_links) >= 0)
