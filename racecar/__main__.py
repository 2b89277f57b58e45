from racecar.cli import main

raise SystemExit(main())
