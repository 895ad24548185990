"""The target's own rig posed to fit the solved frames: joint rotations (joint_fit), sparse corrective shapes
where skinning cannot reach the surface (correctives), the frames as delivered (delivery), and the files that
carry them: the target's own glTF with the clip (skeletal_glb) and UsdSkel (skeletal_usd)."""
