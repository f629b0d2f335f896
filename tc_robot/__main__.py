from tc_robot.cli import main

raise SystemExit(main())
