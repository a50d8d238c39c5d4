#!/usr/bin/env python3
"""The F/T sensor wrenches iDynTree (PyPI `idyntree`) predicts for given motions and contacts,
for wbi's convention check (tests/against_idyntree.rs). Reads one JSON object on stdin:
  {"urdf": path, "joints": [names], "cases": [{"q", "dq", "ddq": [per joint],
   "base_proper_acc", "base_ang_vel", "base_ang_acc": [3, in the base link's frame],
   "contacts": [{"link": name, "wrench": [fx fy fz tx ty tz] in the link's frame about its
   origin}]}]}
Prints {"sensors": [names], "cases": [{"ft": [[6] per sensor], "unknown": [6]}]}: each
sensor's predicted measurement (its frame, iDynTree's reading of the URDF's direction) and
the wrench iDynTree finds at the base link beyond the given contacts (zero for a consistent
motion)."""
import json
import sys

import idyntree.bindings as idt

req = json.load(sys.stdin)
est = idt.ExtWrenchesAndJointTorquesEstimator()
if not est.loadModelAndSensorsFromFileWithSpecifiedDOFs(req["urdf"], req["joints"]):
    sys.exit("iDynTree could not load the model")
model, sensors = est.model(), est.sensors()
for k, j in enumerate(req["joints"]):
    assert model.getJointName(k) == j, (k, model.getJointName(k), j)
base = model.getDefaultBaseLink()
n_ft = sensors.getNrOfSensors(idt.SIX_AXIS_FORCE_TORQUE)
names = [sensors.getSensor(idt.SIX_AXIS_FORCE_TORQUE, i).getName() for i in range(n_ft)]


def vec3(v):
    out = idt.Vector3()
    for i in range(3):
        out.setVal(i, v[i])
    return out


def dofs(cls, values):
    out = cls(model)
    for i, v in enumerate(values):
        out.setVal(i, v)
    return out


results = []
for case in req["cases"]:
    ok = est.updateKinematicsFromFloatingBase(
        dofs(idt.JointPosDoubleArray, case["q"]),
        dofs(idt.JointDOFsDoubleArray, case["dq"]),
        dofs(idt.JointDOFsDoubleArray, case["ddq"]),
        model.getFrameIndex(model.getLinkName(base)),
        vec3(case["base_proper_acc"]),
        vec3(case["base_ang_vel"]),
        vec3(case["base_ang_acc"]),
    )
    assert ok, "updateKinematicsFromFloatingBase"
    contacts = idt.LinkUnknownWrenchContacts(model)
    for c in case["contacts"]:
        link = model.getLinkIndex(c["link"])
        assert link >= 0, c["link"]
        w = idt.Wrench()
        for i in range(6):
            w.setVal(i, c["wrench"][i])
        known = idt.UnknownWrenchContact(idt.NO_UNKNOWNS, idt.Position(0.0, 0.0, 0.0), idt.Direction(), w, 0)
        contacts.addNewContactForLink(link, known)
    # Whatever the motion needs beyond the known contacts (nothing, for a consistent one).
    contacts.addNewUnknownFullWrenchInFrameOrigin(model, model.getFrameIndex(model.getLinkName(base)))
    found = idt.LinkContactWrenches(model)
    predicted = idt.SensorsMeasurements(sensors)
    torques = idt.JointDOFsDoubleArray(model)
    assert est.computeExpectedFTSensorsMeasurements(contacts, predicted, found, torques)
    ft = []
    for i in range(n_ft):
        w = idt.Wrench()
        predicted.getMeasurement(idt.SIX_AXIS_FORCE_TORQUE, i, w)
        ft.append([w.getVal(k) for k in range(6)])
    unknown = found.contactWrench(base, found.getNrOfContactsForLink(base) - 1).contactWrench
    results.append({"ft": ft, "unknown": [unknown.getVal(k) for k in range(6)]})
print(json.dumps({"sensors": names, "cases": results}))
