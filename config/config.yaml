# bonepipe's default workflow: the built-in real-anatomy torso, 43 chest bones of one adult male
# (BodyParts3D, CC BY-SA 2.1 JP); the procedural 46-bone torso is config/torso.tsv.
# Every other key takes its default from config/schema.yaml (listed in the README).
bone_sheet: config/torso_real.tsv
