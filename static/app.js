// Loads the WASM bundle built by `cargo xtask bundle` (static/pkg/). A module script file,
// not inline, because the server's Content-Security-Policy allows only our own scripts.
import init, * as crossinstruct from './pkg/crossinstruct_frontend.js';

try {
  await init();
  window.crossinstruct = crossinstruct;
  document.body.dataset.ready = 'true';
} catch (e) {
  const status = document.getElementById('status');
  if (status) {
    status.textContent = 'The app could not start: ' + e;
    status.className = 'status-error';
  }
  throw e;
}
