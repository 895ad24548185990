"""The target's own rig posed to fit the solved frames: joint rotations (joint_fit), sparse corrective shapes
where skinning cannot reach the surface (correctives), the frames as delivered (delivery), a rig for a bare
target from the source's (carried_rig), and the files that carry them: the target's own glTF with the clip
(skeletal_glb) and UsdSkel (skeletal_usd)."""
