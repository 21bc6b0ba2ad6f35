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

// The 3D viewer (three.js, about 2 MB of modules, and the GLB: fetched only then) starts after
// the page's first contentful paint, so the package page shows its facts first and creating the
// WebGL context never delays that paint.
const viewer = document.getElementById("viewer");
if (viewer && viewer.dataset.module) {
  let started = false;
  const go = () => {
    if (!started) {
      started = true;
      setTimeout(() => { import(viewer.dataset.module); }, 0);
    }
  };
  if ((PerformanceObserver.supportedEntryTypes || []).includes("paint")) {
    new PerformanceObserver((list, observer) => {
      if (list.getEntriesByName("first-contentful-paint").length) {
        observer.disconnect();
        go();
      }
    }).observe({ type: "paint", buffered: true });
    setTimeout(go, 1500);  // no paint entry (a hidden tab): start anyway
  } else {
    requestAnimationFrame(() => requestAnimationFrame(go));
  }
}
