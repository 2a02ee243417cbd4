import sys

from cbdpi.analysis.report import main

sys.exit(main())
