// Focus the page's main action, so that Enter alone moves a keyboard user on (Chromium
// ignores the autofocus attribute on links).
(function () {
  "use strict";
  var el = document.querySelector("[autofocus]");
  if (el && document.activeElement !== el) { el.focus(); }
}());
