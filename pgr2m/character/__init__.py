"""Characters and retargeting: a motion on the animator's own character, in its own skeleton and mesh.

Contents
--------
* :mod:`.skeleton` — :class:`Character` (joints, parents, rest pose in metres/Y up, its glTF document) and
  ``read_character(path)`` for ``.bvh``, ``.glb``, ``.gltf``, ``.fbx``, ``.usd*``.
* :mod:`.gltf_textures` — a glTF character's files beside it and its textures: references checked, files embedded.
* :mod:`.usd_character` — a UsdSkel character (joints, rest/bind transforms, metersPerUnit/upAxis, skinned meshes).
* :mod:`.mapping` — ``map_joints(character, user_map=None) -> JointMap``: built-in profiles (Mixamo, Unreal
  mannequin, SMPL, CMU, Bandai Namco), name matching with left/right detection, a user map file on top; a clear
  error naming what is missing.
* :mod:`.rest_pose` — a rest pose that stands and faces +Z (a take's flattest frame), and where the file places
  its character (armature node, Skeleton prim).
* :mod:`.feet` — a motion's flat foot measured, toes bent off the floor, a leg's knee placed onto its ankle.
* :mod:`.transfer` — ``retarget(motion, character, joint_map, config) -> Retargeted``: rest-pose alignment,
  rotations onto the character's bone lengths, the root path scaled by leg length, leg IK onto the scaled ankles.
* :mod:`.own_pose` — a motion on a character's own joints posed on it exactly (``pose_deltas``, ``posed``), and
  ``onto_take(edited, take, character, kept)``: an edit of a take on the take's skeleton, its kept frames exact.
* :mod:`.writers` — ``write_retargeted(result, path, options)`` and ``retarget_to_file(motion, character, out,
  target=None, joint_map=None, **options)``: the character's own glTF animated, or its skeleton as BVH, USD, FBX.
* :mod:`.procedural` — test characters made by the project (Mixamo- and Unreal-named, other proportions, A-pose,
  fingers and twist bones, no spine chain), written as BVH or skinned GLB.
"""

from pgr2m.character.mapping import JointMap, map_joints
from pgr2m.character.own_pose import onto_take
from pgr2m.character.skeleton import Character, read_character
from pgr2m.character.transfer import RetargetConfig, Retargeted, retarget
from pgr2m.character.writers import OUTPUT_SUFFIXES, retarget_to_file, write_retargeted

__all__ = [
    "Character",
    "read_character",
    "JointMap",
    "map_joints",
    "RetargetConfig",
    "Retargeted",
    "retarget",
    "onto_take",
    "write_retargeted",
    "retarget_to_file",
    "OUTPUT_SUFFIXES",
]
