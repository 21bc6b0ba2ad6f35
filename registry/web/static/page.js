// Every page: copy buttons (data-copy names the element whose text is copied). No inline script
// anywhere: the Content-Security-Policy allows only this origin's script files.
for (const button of document.querySelectorAll("button.copy[data-copy]")) {
  button.addEventListener("click", async () => {
    const source = document.getElementById(button.dataset.copy);
    if (!source) return;
    try {
      await navigator.clipboard.writeText(source.textContent.trim());
      button.textContent = "Copied";
    } catch {
      const range = document.createRange();
      range.selectNodeContents(source);
      const selection = window.getSelection();
      selection.removeAllRanges();
      selection.addRange(range);
      button.textContent = "Selected";
    }
    setTimeout(() => { button.textContent = "Copy"; }, 1500);
  });
}

// The 3D viewer (three.js, about 1.5 MB of modules) loads after the page's first paint, so the
// package page shows its facts at once and the preview follows.
const viewer = document.getElementById("viewer");
if (viewer && viewer.dataset.module) {
  requestAnimationFrame(() => setTimeout(() => { import(viewer.dataset.module); }, 0));
}
