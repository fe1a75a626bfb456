"""The house family: procedural floor plans (``layout``), the panorama raycaster
(``raycaster``) and the house-navigation Ex-BMDP (``env``)."""
