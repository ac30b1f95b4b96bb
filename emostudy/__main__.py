from emostudy.cli import main

raise SystemExit(main())
