"""`python -m rollover_kinematics` is the `rollover-kinematics` command."""
import sys

from rollover_kinematics.cli import main

sys.exit(main())
