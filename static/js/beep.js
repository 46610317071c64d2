// Audible 3-2-1 countdown with WebAudio (no audio files).

let audioCtx = null;

function context() {
  const AC = window.AudioContext || window.webkitAudioContext;
  if (!AC) return null;
  if (!audioCtx) audioCtx = new AC();
  if (audioCtx.state === "suspended") audioCtx.resume();
  return audioCtx;
}

/** A short sine beep; ``freq`` [Hz], ``dur`` [s]. Silent (no error) without WebAudio. */
export function beep(freq = 880, dur = 0.18, gain = 0.35) {
  const ctx = context();
  if (!ctx) return;
  const osc = ctx.createOscillator();
  const g = ctx.createGain();
  osc.type = "sine";
  osc.frequency.value = freq;
  const t = ctx.currentTime;
  g.gain.setValueAtTime(0, t);
  g.gain.linearRampToValueAtTime(gain, t + 0.01);
  g.gain.setValueAtTime(gain, t + dur - 0.03);
  g.gain.linearRampToValueAtTime(0, t + dur);
  osc.connect(g).connect(ctx.destination);
  osc.start(t);
  osc.stop(t + dur + 0.02);
}

/**
 * Show 3, 2, 1 (one per ``stepMs``) with a beep each, then a long high "go" beep, and
 * resolve. ``onStep(label)`` updates the display. ``signal`` (AbortSignal) cancels:
 * the promise rejects and nothing more sounds.
 */
export function countdown(onStep, { stepMs = 1000, signal } = {}) {
  return new Promise((resolve, reject) => {
    const steps = ["3", "2", "1"];
    let i = 0;
    let timer = null;
    const abort = () => { clearTimeout(timer); reject(new DOMException("countdown aborted", "AbortError")); };
    if (signal) {
      if (signal.aborted) return abort();
      signal.addEventListener("abort", abort, { once: true });
    }
    const tick = () => {
      if (i < steps.length) {
        onStep(steps[i]);
        beep(660, 0.18);
        i += 1;
        timer = setTimeout(tick, stepMs);
      } else {
        onStep("GO");
        beep(1320, 0.45);
        if (signal) signal.removeEventListener("abort", abort);
        resolve();
      }
    };
    tick();
  });
}
