"""The robot-arm family: the 3x3 arm Ex-BMDP (``env``), its camera renderer (``render``)
and the exogenous distractors drawn into the room (``distractors``)."""
