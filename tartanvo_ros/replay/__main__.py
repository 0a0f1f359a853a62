"""``python -m tartanvo_ros.replay`` = ``tartanvo-replay``."""
import sys

from tartanvo_ros.replay.cli import main

sys.exit(main())
