from bridgescan.cli import main

main()
