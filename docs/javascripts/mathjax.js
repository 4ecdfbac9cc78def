// MathJax 3 configuration for pymdownx.arithmatex (generic mode): typeset only the
// spans and blocks that arithmatex marks. The MathJax component itself is served from
// this site (assets/mathjax/, copied from a Python package at build time), so formulas
// render without a network.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex",
  },
};
