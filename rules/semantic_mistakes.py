"""The table of common semantic mistakes in `.rules` files and what the checker says.

The syntax mistakes are in :data:`gmrules.rules.mistakes.MISTAKES` (the parser's table);
this one holds the mistakes the static checks of :mod:`gmrules.rules.check` catch in files
that parse.  ``tests/test_error_table.py`` walks both: every example must get its entry's
code, and the first diagnostic of that code must have the entry's message exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PRELUDE_2D", "PRELUDE_3D", "SEMANTIC_MISTAKES", "SemanticMistake"]

PRELUDE_2D = """gmap 2
embedding pos : vec3 on vertex
embedding vel : vec3 on vertex = 0
embedding force : vec3 on vertex = 0
embedding k : float on <a0>
"""
"""Declarations the 2D examples are checked after."""

PRELUDE_3D = """gmap 3
embedding pos : vec3 on vertex
"""
"""Declarations the 3D examples are checked after."""

_SPRING = "attribute spring(e: <a0>) { e.force += e.k * (e.a0.pos - e.pos) }\n"
_SEW = """rule sew(n0: <a0>, n1: <a0>) {
    left  { n0 -a2- n0  n1 -a2- n1 }
    right { n0 -a2- n1 }
    n0.pos = (n0.pos + n1.pos) / 2
    n0.vel = (n0.vel + n1.vel) / 2
    n0.force = n0.force + n1.force
}
"""


@dataclass(frozen=True)
class SemanticMistake:
    """One common mistake the checker catches.

    Attributes:
        code: the diagnostic code it gets.
        message: the exact message of the first diagnostic with that code.
        example: the mistake, checked after ``prelude``.
        prelude: declarations the example needs.
        about: what the mistake is, in words.
    """

    code: str
    message: str
    example: str
    about: str
    prelude: str = PRELUDE_2D

    @property
    def text(self) -> str:
        """The whole text that is checked."""
        return self.prelude + self.example


SEMANTIC_MISTAKES: tuple[SemanticMistake, ...] = (
    SemanticMistake(
        "E-alpha-range", "a4 does not exist in a 3-G-map",
        "rule r(n0: <a0,a4>) { left { n0 } right { n0 } }\n",
        "an alpha beyond the dimension (a4 in a 3-G-map)", PRELUDE_3D),
    SemanticMistake(
        "E-alpha-range", "a3 does not exist in a 2-G-map",
        "rule r(n0: <a0>) { left { n0 -a3- n0 } right { n0 -a3- n0 } }\n",
        "an arc of an alpha beyond the dimension"),
    SemanticMistake(
        "E-unknown-embedding", "unknown embedding 'poss'",
        "attribute move(v: vertex) { v.poss = v.pos }\n",
        "a misspelt embedding in an attribute rule"),
    SemanticMistake(
        "E-unknown-embedding", "unknown embedding 'vell'",
        "rule r(n0: <a2>) {\n  left { n0 -a0- n1:<a2> }\n"
        "  right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }\n  m0.vell = n0.vel\n}\n",
        "a misspelt embedding in a node expression"),
    SemanticMistake(
        "E-needs-reduction", "",
        "attribute spring(e: <a0>) { e.force = e.k * (e.a0.pos - e.pos) }\n",
        "'=' into a cell that several rows share, where a reduction '+=' is needed"),
    SemanticMistake(
        "W-read-after-reduction",
        "'force' is reduced into at line 7: reductions land after the rule, so this reads "
        "its value from before the rule",
        "attribute drag(v: vertex) {\n  v.force -= 0.1 * v.vel\n"
        "  v.vel = v.vel + 0.01 * v.force\n}\n",
        "reading a reduction's target later in the rule, expecting the sum so far"),
    SemanticMistake(
        "W-int-wrap",
        "'n' grows by a product of ints of itself: 64-bit integers wrap around silently "
        "beyond 2^63 - 1 (about 9.2e18), in both back ends",
        "embedding n : int on vertex = 1\nattribute grow(v: vertex) { v.n = v.n * 3 }\n",
        "an int that grows by products, which wraps around past 2^63 with no error"),
    SemanticMistake(
        "E-hook-underscore", "the label of hook 'n0' contains '_'",
        "rule r(n0: <a0,_>) { left { n0 } right { n0 } }\n",
        "a hook's label with '_'"),
    SemanticMistake(
        "E-label-length", "label <a0,a1> of 'n1' has 2 positions but hook 'n0' <a0> has 1",
        "rule r(n0: <a0>) { left { n0 -a2- n1:<a0,a1> } right { n0 -a2- n1 } }\n",
        "a label of the wrong length"),
    SemanticMistake(
        "E-node-relabel", "node 'n1' is labelled <a1> here but <a0> at line 6",
        "rule r(n0: <a0>) { left { n0 -a2- n1:<a0>; n1:<a1> } right { n0 -a2- n1 } }\n",
        "a node mentioned twice with two labels"),
    SemanticMistake(
        "E-missing-label", "new node 'm0' has no label",
        "rule r(n0: <a0>) { left { n0 -a2- n0 } right { n0 -a2- m0 } }\n",
        "a new node without a label"),
    SemanticMistake(
        "E-no-hook", "this part of the left graph (n2) has no hook",
        "rule r(n0: <a0>) { left { n0 n2:<a0> } right { n0 n2 } }\n",
        "a part of the left graph without a hook"),
    SemanticMistake(
        "E-hooks-connected",
        "hooks 'n0' and 'n1' are in the same connected part of the left graph",
        "rule r(n0: <a0>, n1: <a0>) { left { n0 -a2- n1 } right { n0 -a2- n1 } }\n",
        "two hooks in one connected part of the left graph"),
    SemanticMistake(
        "E-hook-not-left", "hook 'n1' does not appear in the left graph",
        "rule r(n0: <a0>, n1: <a0>) { left { n0 } right { n0 } }\n",
        "a hook missing from the left graph"),
    SemanticMistake(
        "E-alpha-twice",
        "node 'n0' has a0 twice on the left: in its label and an arc -a0- to 'n1' at line 6:30",
        "rule r(n0: <a0>) { left { n0 -a0- n1:<a0> } right { n0 -a0- n1 } }\n",
        "an alpha both in a node's label and on an explicit arc"),
    SemanticMistake(
        "E-incidence-deleted",
        "deleted node 'n1' must carry every alpha a0..a2; a1 is missing",
        "rule r(n0: <a0>) { left { n0 -a2- n1:<a0> } right { n0 -a2- n0 } }\n",
        "a deleted node missing an alpha"),
    SemanticMistake(
        "E-incidence-created",
        "created node 'm0' must carry every alpha a0..a2; a2 is missing",
        "rule r(n0: <a0>) { left { n0 } right { n0 m0:<a0> -a1- m0 } }\n",
        "a created node missing an alpha"),
    SemanticMistake(
        "E-incidence-preserved",
        "preserved node 'n1' loses a2 ({a0,a2} on the left, {a0} on the right)",
        "rule r(n0: <a0>) { left { n0 -a2- n1:<a0> } right { n0 -a2- n0  n1 } }\n",
        "a preserved node that loses an alpha"),
    SemanticMistake(
        "E-ijij-cycle", "a0a2a0a2 is not a cycle at 'm0' on the right: it ends at 'm2'",
        "rule r(n0: <a1>) {\n  left { n0 }\n"
        "  right { n0  m0:<a1> -a0- m1:<a1>  m0 -a2- m2:<a1>  m1 -a2- m1  m2 -a0- m2 }\n}\n",
        "new nodes whose a0 and a2 links do not form a0a2a0a2 cycles"),
    SemanticMistake(
        "E-ijij-cycle",
        "a0a2a0a2 is not a cycle at 'n0' on the right: its a2 link changes but a0 is not in "
        "the rule, so where a0 leads is unknown",
        "rule r(n0: <a1>) { left { n0 -a2- n1:<a1> } right { n0 -a2- n0  n1 -a2- n1 } }\n",
        "unsewing a2 without matching the a0 links (a corner instead of an edge)"),
    SemanticMistake(
        "E-merge-needs-expression",
        "the vertex orbits of 'n0' and 'n1' merge into one, and 'pos' has no expression for it",
        _SEW.replace("    n0.pos = (n0.pos + n1.pos) / 2\n", ""),
        "sewing two vertices without saying which position the merged vertex gets"),
    SemanticMistake(
        "E-duplicate-expression",
        "'pos' of the vertex orbit of 'm1' is already set by m0.pos at line 9",
        "rule r(n0: <a2>) {\n  left { n0 -a0- n1:<a2> }\n"
        "  right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }\n"
        "  m0.pos = n0.pos\n  m1.pos = n1.pos\n}\n",
        "two expressions for one new orbit"),
    SemanticMistake(
        "E-created-node-read", "'m0' is a new node: it has no values before the rewrite",
        "rule r(n0: <a2>) {\n  left { n0 -a0- n1:<a2> }\n"
        "  right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }\n  m0.pos = m0.pos * 2\n}\n",
        "a node expression reading a node the rule creates"),
    SemanticMistake(
        "E-unknown-node", "'m9' is not a node of the right graph",
        "rule r(n0: <a0>) { left { n0 } right { n0 }\n  m9.pos = n0.pos }\n",
        "a node expression on a node that does not exist"),
    SemanticMistake(
        "E-type", "the guard of rule 'r' is a float, not a bool",
        "rule r(n0: <a0>) when n0.k { left { n0 } right { n0 } }\n",
        "a guard that is not a condition"),
    SemanticMistake(
        "W-default-embedding",
        "the new vertex orbit of 'm0' (with m1) has no expression for vel, force: they get "
        "their default value",
        "rule split_edge(n0: <a2>) {\n  left { n0 -a0- n1:<a2> }\n"
        "  right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }\n"
        "  m0.pos = (n0.pos + n1.pos) / 2\n}\n",
        "new cells without an expression get the default (a warning)"),
    SemanticMistake(
        "E-policy-type", "embedding 'tag' is a int: it cannot interpolate",
        "embedding tag : int on vertex new interpolate\n",
        "an int or bool embedding declared to interpolate on new cells"),
    SemanticMistake(
        "E-placement", "'n0' is a preserved node: only a new node is placed",
        "rule split_edge(n0: <a2>) {\n  left { n0 -a0- n1:<a2> }\n"
        "  right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }\n"
        "  n0 = mix(n0, n1, 0.5)\n}\n",
        "placing a node that the rule does not create"),
    SemanticMistake(
        "W-new-cell-default", "apply split_edge: the new vertex orbit of 'm0' gets the default "
        "value of vel, force, which the scene reads",
        'use "std/topology2d"\n'
        "scene s { mesh grid(2, 2); step { apply split_edge; integrate verlet } }\n",
        "a scene's rewrite that leaves what the scene reads at its default on new cells"),
    SemanticMistake(
        "W-merge-default", "apply collapse_edge_tri: the vertex orbits of 'q2' and 'q5' "
        "merge, and temp, which the scene reads, gets its default value there",
        'use "std/coarsen2d"\nembedding temp : float on vertex = 7\n'
        "attribute heat(v: vertex) { v.temp = v.temp + 1 }\n"
        "scene s { mesh grid(4, 4, tri=\"alternate\"); step { heat; apply collapse_edge_tri } }\n",
        "a scene's rewrite that merges cells of an embedding the rule cannot see"),
    SemanticMistake(
        "E-unknown-rule", "unknown attribute rule 'sprng'",
        _SPRING + "scene s { mesh grid(2, 2); step { sprng } }\n",
        "a scene naming an attribute rule that does not exist"),
    SemanticMistake(
        "E-unknown-rule", "unknown topological rule 'tear'",
        "scene s { mesh grid(2, 2); step { apply tear } }\n",
        "a scene applying a topological rule that does not exist"),
    SemanticMistake(
        "E-call-topological", "'sew' is a topological rule: it is applied, not called",
        _SEW + "scene s { mesh grid(2, 2); step { sew } }\n",
        "a topological rule called like an attribute rule"),
    SemanticMistake(
        "E-apply-attribute", "'spring' is an attribute rule: it is called, not applied",
        _SPRING + "scene s { mesh grid(2, 2); step { apply spring } }\n",
        "an attribute rule applied like a topological rule"),
    SemanticMistake(
        "E-unknown-integrator", "unknown integrator 'symplectic'",
        "scene s { mesh grid(2, 2); step { integrate symplectic } }\n",
        "an integrator that does not exist"),
    SemanticMistake(
        "E-integrate-option", "'static' has no option 'tolerance'",
        "scene s { mesh grid(2, 2); step { integrate static(tolerance=1e-9) } }\n",
        "an option a solver does not have"),
    SemanticMistake(
        "E-unknown-generator", "unknown mesh generator 'grd'",
        "scene s { mesh grd(2, 2) }\n",
        "a mesh generator that does not exist"),
    SemanticMistake(
        "E-mesh-dimension", "box builds a 3-G-map but this program is a 2-G-map",
        "scene s { mesh box(2, 2, 2) }\n",
        "a generator of another dimension than the program's"),
    SemanticMistake(
        "E-generator-args", "a cell count of grid must be a positive integer, not 0",
        "scene s { mesh grid(0, 2) }\n",
        "a generator with a bad cell count"),
    SemanticMistake(
        "E-scene-no-mesh", "scene 's' has no mesh",
        "scene s { step { integrate verlet } }\n",
        "a scene without a mesh"),
    SemanticMistake(
        "E-type", "'fix' takes a condition over the vertex v, not a float",
        "scene s { mesh grid(2, 2); fix v.pos.y }\n",
        "a fix that is not a condition"),
    SemanticMistake(
        "E-run-steps", "the number of steps must be positive",
        "scene s { mesh grid(2, 2); run 0 steps }\n",
        "a run of zero steps"),
    SemanticMistake(
        "E-unknown-embedding", "'write vell': unknown embedding 'vell'",
        'scene s { mesh grid(2, 2); run 10 steps every 1 -> "out.vtu" write pos, vell }\n',
        "a run writing an embedding that does not exist"),
    SemanticMistake(
        "E-param-type", "parameter 'g' is a mat3; parameters are numbers or vec3s",
        "param g = I3 * 2\n",
        "a matrix parameter"),
    SemanticMistake(
        "E-empty-program", "'apply { }' applies no rule",
        "scene s { mesh grid(2, 2); step { apply { } } }\n",
        "an apply program that names no rule"),
    SemanticMistake(
        "W-hides-clock", "parameter 't' hides the simulated time 't' in every expression",
        "param t = 0.5\n",
        "a parameter named like the simulated time"),
    SemanticMistake(
        "E-dart-as-value", "this is a dart, not a value",
        "attribute a(t: vertex) { t.pos = vec3(t, 0, 0) }\n",
        "reading the time in a rule whose variable is named t"),
    SemanticMistake(
        "E-param-cycle", "parameter 'a' depends on itself",
        "param a = b * 2, b = a + 1\n",
        "parameters defined in terms of each other"),
    SemanticMistake(
        "E-not-constant", "the default of embedding 'm' must be a constant",
        "embedding m : float on vertex = v.pos\n",
        "an embedding default that reads the mesh"),
    SemanticMistake(
        "E-type", "the default of 'flag' is a float but 'flag' is a bool",
        "embedding flag : bool on vertex = 1.5\n",
        "an embedding default of the wrong type"),
    SemanticMistake(
        "E-duplicate", "",
        "attribute spring(e: <a0>) { e.force += e.k }\nattribute spring(e: <a0>) { }\n",
        "two declarations of one name"),
    SemanticMistake(
        "E-init-item", "'integrate symplectic_euler' cannot be in init: time steps are in step",
        "scene s { mesh grid(2, 2); init { integrate symplectic_euler } }\n",
        "an integrator in init"),
    SemanticMistake(
        "W-no-integrate", "the step computes 'force' but has no 'integrate': nothing will move",
        "scene s { mesh grid(2, 2); step { force = vec3(0, -9.81, 0) } }\n",
        "forces that nothing integrates"),
    SemanticMistake(
        "E-int-overflow", "this integer is 9223372036854775808, outside the 64-bit range: it "
        "would wrap around",
        "attribute a(v: vertex) { v.pos = vec3(4611686018427387904 * 2, 0, 0) }\n",
        "integer constants whose value wraps around"),
    SemanticMistake(
        "E-use-dimension", "'std/topology3d' is written for 3-G-maps and this program is a "
        "2-G-map",
        'use "std/topology3d"\n',
        "a library of another dimension"),
    SemanticMistake(
        "E-no-derivative", "mean() of pos over an orbit has no derivative, and 'integrate "
        "implicit_euler' needs the Jacobian of the force of centre",
        "attribute centre(f: face) {\n"
        "  f.force += mean(f.<a0,a1>.pos) - f.pos\n}\n"
        "scene s { mesh grid(2, 2); step { centre; integrate implicit_euler } }\n",
        "a force without a derivative (a reduction of pos), for an integrator that needs the "
        "Jacobian"),
)
"""Every known semantic mistake; an empty message is that of the module that reports it."""
