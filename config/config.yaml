# bonepipe's default workflow: the built-in 46-bone adult male torso.
# Every other key takes its default from config/schema.yaml (listed in the README).
bone_sheet: config/torso.tsv
