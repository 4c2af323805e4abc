import sys

from epipolar.cli import main

sys.exit(main())
