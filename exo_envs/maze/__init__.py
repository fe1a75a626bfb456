"""The maze family: layouts (``layout``), their tile-atlas renderer (``render``) and the
multi-maze Ex-BMDP (``env``: NineMaze, ResetMaze)."""
