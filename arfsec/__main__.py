from arfsec.cli import main

main()
