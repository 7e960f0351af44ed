"""Our procedural actions (``stages.synth.motion``) in each source's label space (the documented
names are in the readers)."""

HUMANACT12_FINE = {"walk": 201, "jump": 402, "sit": 701, "throw": 1201, "arm_raise": 604, "wave": 1001}
UESTC_ACTION = {"walk": 1, "jump": 7, "sit": 3, "throw": 12, "arm_raise": 29, "wave": 18}
