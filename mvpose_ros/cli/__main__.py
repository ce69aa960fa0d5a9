"""Allow `python -m mvpose_ros.cli`."""

import sys

from mvpose_ros.cli import main

sys.exit(main())
