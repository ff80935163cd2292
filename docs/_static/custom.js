// Table cells wrap between words, never inside one: a browser may also end a line after a hyphen, a slash, a "+" or
// "::" ("Hopper-" / "v5", "medium-" / "expert"), so each word of a cell that holds such a character is kept on one
// line (white-space: nowrap, .nobr in custom.css). Text with TeX in it is left to MathJax.
document.addEventListener("DOMContentLoaded", () => {
  const cells = document.querySelectorAll(".rst-content table.docutils td, .rst-content table.docutils th");
  for (const cell of cells) {
    const walker = document.createTreeWalker(cell, NodeFilter.SHOW_TEXT);
    const nodes = [];
    for (let node = walker.nextNode(); node; node = walker.nextNode()) nodes.push(node);
    for (const node of nodes) {
      const text = node.textContent;
      if (/\\\(|\\\[|\$/.test(text) || !/[^\s\w][^\s]/.test(text)) continue;
      const parts = document.createDocumentFragment();
      for (const part of text.split(/(\s+)/)) {
        if (part.length > 1 && /[^\s\w]/.test(part) && !/^\s+$/.test(part)) {
          const word = document.createElement("span");
          word.className = "nobr";
          word.textContent = part;
          parts.appendChild(word);
        } else if (part) {
          parts.appendChild(document.createTextNode(part));
        }
      }
      node.replaceWith(parts);
    }
  }
});
