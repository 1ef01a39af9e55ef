# Checks of the documentation against the tree (no build products needed).
# docs.design_citations: every section of docs/design.md that the code and the READMEs cite exists, and
# nothing cites the design brief that is not in the repository.
find_program(LANCIO_DOCS_PYTHON NAMES python3 REQUIRED)
add_test(NAME docs.design_citations
         COMMAND ${LANCIO_DOCS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_design_citations.py ${PROJECT_SOURCE_DIR})
set_tests_properties(docs.design_citations PROPERTIES LABELS docs)
