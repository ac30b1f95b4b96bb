// Live numbers for the experimenter: poll the overview, redraw the balance, reload the
// participant list when it changed (unless the experimenter is typing a reason).
(function () {
  "use strict";
  var last = null;
  document.querySelectorAll("form.withdraw").forEach(function (f) {
    f.addEventListener("submit", function (ev) {
      if (!window.confirm("Withdraw this participant and delete their responses?")) {
        ev.preventDefault();
      }
    });
  });
  function poll() {
    fetch("participants.json", { credentials: "same-origin" }).then(function (r) {
      return r.ok ? r.json() : null;
    }).then(function (data) {
      if (!data) { return; }
      document.getElementById("n-responses").textContent = data.responses;
      document.getElementById("n-screened-out").textContent = data.screened_out;
      var sig = JSON.stringify([data.balance, data.participants.map(function (p) {
        return [p.code, p.state, p.answered];
      })]);
      var typing = document.activeElement && document.activeElement.tagName === "INPUT";
      if (last !== null && sig !== last && !typing) { window.location.reload(); }
      last = sig;
    }).catch(function () {});
  }
  poll();
  setInterval(poll, 5000);
}());
