"""Auto-detect: what the role picker (``scene.pick_roles``) finds in a scene, shown in the panel
and made explicit on request.

The findings are the picker's own, so Auto-detect and every command report the same roles for
the same scene (the README's *Which objects play which part*).
"""

from dataclasses import dataclass

from ..blender.scene import ERROR, OK, WARNING, Finding, object_role, pick_roles

__all__ = ("ERROR", "OK", "WARNING", "Finding", "SceneCheck", "assign_roles", "check_scene", "store_findings")


@dataclass
class SceneCheck:
    """``findings`` in order; ``roles``: what the picker resolved (None on an error);
    ``ior``: the water material's IOR (None when it has none)."""

    findings: list
    roles: object = None
    ior: float = None

    @property
    def ok(self):
        return self.roles is not None and not any(f.level == ERROR for f in self.findings)


def check_scene(scene):
    """The ``SceneCheck`` of ``scene``: ``scene.pick_roles`` with the panel's settings."""
    pick = pick_roles(scene)
    return SceneCheck(pick.findings, pick.roles, pick.roles.ior if pick.roles is not None else None)


def assign_roles(scene, check):
    """Make what ``check`` found explicit: Caustic Roles of the objects still on Auto, the Light
    setting, and the IOR setting from the water's material. Returns the number of roles set."""
    props = scene.caustic_volumes
    roles = {"Water": "WATER", "Receiver": "RECEIVER", "Occluder": "OCCLUDER"}
    changed = 0
    for finding in check.findings:
        obj = scene.objects.get(finding.name)
        if obj is None or finding.level != OK:
            continue
        if finding.role == "Light" and props.light != obj:
            props.light = obj
        elif finding.role in roles and object_role(obj) == "AUTO":
            obj.caustic_volumes.role = roles[finding.role]
            changed += 1
    if check.ior is not None:
        props.ior = check.ior
    return changed


def store_findings(scene, check):
    """Put the findings in ``scene.caustic_volumes.findings`` (what the panel lists)."""
    findings = scene.caustic_volumes.findings
    findings.clear()
    for finding in check.findings:
        item = findings.add()
        item.role, item.object_name, item.level, item.reason = (finding.role, finding.name, finding.level,
                                                                finding.reason)
