"""Editor support for `.rules` files: the words of the language for highlighters
(:mod:`gmrules.editors.words`) and a Pygments lexer (:mod:`gmrules.editors.lexer`,
registered as the ``rules`` lexer).  ``editors/vscode/`` beside this package is a VS Code
extension with a TextMate grammar.

Nothing in the engine or the language imports this package: the Pygments lexer is loaded by
Pygments itself (mkdocs, Sphinx, ``pygmentize``) through its entry point.
"""
