# End-to-end checks of the sulvio CLI.
add_test(NAME cli.help COMMAND sulvio --help)
add_test(NAME cli.eval.help COMMAND sulvio eval --help)
set_tests_properties(cli.eval.help PROPERTIES PASS_REGULAR_EXPRESSION "--max-diff.*0.01")
