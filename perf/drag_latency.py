"""drag_latency.py - from a drag in the control room to the updated preview
shown, in headless Chromium (Selenium), for perf/display.sh.

  drag_latency.py N CSVOUT -- COMMAND...
      starts COMMAND (a brickwall-render with --http 127.0.0.1:0), loads
      the page, and N times drags the pointer 30 px across the preview
      (Selenium's ActionChains: real input events through the browser), a
      drag every DRAG_GAP_S (default 1.0) seconds whatever the renderer is
      doing (refining or idle, as a user's drags come).  Writes one CSV row
      per drag: drag,latency_ms,answer_ms,event_ms,pass_shown,load1 (the
      1-minute load average then) -- times from
      the drag's first pointermove, measured in the page
      (performance.now()): answer_ms when the orbit POST it caused was
      answered (the command applied on every rank), event_ms when the
      page's event stream got the first pass published after that answer,
      latency_ms when the first preview image requested after that event
      had loaded into the page's <img> and the next animation frame ran
      (the updated preview shown; the page marks its <img> with the number
      of the request its picture answered, data-n).  Prints the median.

The page's own code is not changed: a script added before it loads
(CDP Page.addScriptToEvaluateOnNewDocument) wraps fetch and EventSource
and listens for pointer and load events.
"""
import csv
import os
import re
import statistics
import subprocess
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By

HOOK = r"""
window.__bw = {armed: false, t0: 0, tAnswer: 0, tEvent: 0, seqAt: -1, tShown: 0, pass: -1};
window.__bw.arm = function () {
  Object.assign(window.__bw, {armed: true, t0: 0, tAnswer: 0, tEvent: 0, seqAt: -1, tShown: 0,
                              pass: -1});
};
window.addEventListener('pointermove', function (e) {
  const b = window.__bw;
  if (b.armed && !b.t0 && e.buttons)
    b.t0 = performance.now();
}, true);
const realFetch = window.fetch;
window.fetch = function (url, opts) {
  const p = realFetch.apply(this, arguments);
  const b = window.__bw;
  if (b.armed && String(url).indexOf('/api/command') >= 0 && opts && opts.body &&
      String(opts.body).indexOf('orbit') >= 0)
    p.then(function () { if (b.armed && b.t0 && !b.tAnswer) b.tAnswer = performance.now(); });
  return p;
};
const RealES = window.EventSource;
window.EventSource = function (url) {
  const es = new RealES(url);
  /* registered before the page sets onmessage, so this runs first */
  es.addEventListener('message', function (m) {
    const b = window.__bw;
    if (b.armed && b.tAnswer && !b.tEvent) {
      b.tEvent = performance.now();
      b.seqAt = seq;   /* the page's preview counter: later requests show this pass or newer */
      try { b.pass = JSON.parse(m.data).pass; } catch (e) { b.pass = -1; }
    }
  });
  return es;
};
document.addEventListener('load', function (e) {
  const b = window.__bw, t = e.target;
  if (!b.armed || !b.tEvent || b.tShown || !t || t.id !== 'preview')
    return;
  if (Number(t.dataset.n) > b.seqAt)
    requestAnimationFrame(function () { if (!b.tShown) b.tShown = performance.now(); });
}, true);
"""


def start_renderer(cmd):
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, bufsize=0)
    t_end = time.time() + 600
    err = b''
    while time.time() < t_end:
        line = p.stderr.readline()
        if not line:
            raise RuntimeError('the renderer ended before saying its port: %r' % err[-400:])
        err += line
        m = re.search(rb'http on port (\d+)', line)
        if m:
            return p, int(m.group(1))
    raise RuntimeError('no port')


def main(n, csvout, cmd):
    gap = float(os.environ.get('DRAG_GAP_S', '1.0'))
    p, port = start_renderer(cmd)
    opts = webdriver.ChromeOptions()
    for a in ['--headless=new', '--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage',
              '--window-size=1400,1000', '--no-first-run', '--disable-extensions']:
        opts.add_argument(a)
    opts.binary_location = '/usr/bin/chromium'
    d = webdriver.Chrome(service=Service('/usr/bin/chromedriver'), options=opts)
    rows = []
    try:
        d.execute_cdp_cmd('Page.addScriptToEvaluateOnNewDocument', {'source': HOOK})
        d.set_page_load_timeout(60)
        d.get('http://127.0.0.1:%d/' % port)
        img = d.find_element(By.ID, 'preview')
        t_end = time.time() + 600
        while time.time() < t_end and not d.execute_script(
                'return arguments[0].complete && arguments[0].naturalWidth', img):
            time.sleep(0.2)
        time.sleep(2.0)
        for k in range(n):
            d.execute_script('window.__bw.arm()')
            ActionChains(d).move_to_element(img).click_and_hold().move_by_offset(15, 0) \
                .move_by_offset(15, 0).release().perform()
            t_end = time.time() + 60
            b = None
            while time.time() < t_end:
                b = d.execute_script('return window.__bw')
                if b['tShown']:
                    break
                time.sleep(0.01)
            if not b or not b['tShown']:
                raise RuntimeError('drag %d: no updated preview within 60 s: %r' % (k, b))
            with open('/proc/loadavg') as f:
                load = float(f.read().split()[0])
            rows.append((k, b['tShown'] - b['t0'], b['tAnswer'] - b['t0'],
                         b['tEvent'] - b['t0'], b['pass'], load))
            print('drag %d: %.1f ms (answer %.1f, event %.1f, pass %d, load %.2f)' % rows[-1])
            sys.stdout.flush()
            time.sleep(gap)
    finally:
        d.quit()
        p.terminate()
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
    with open(csvout, 'w', newline='') as f:
        w = csv.writer(f, lineterminator='\n')
        w.writerow(['drag', 'latency_ms', 'answer_ms', 'event_ms', 'pass_shown', 'load1'])
        for r in rows:
            w.writerow([r[0], '%.2f' % r[1], '%.2f' % r[2], '%.2f' % r[3], r[4], r[5]])
    med = statistics.median(r[1] for r in rows)
    print('median %.1f ms over %d drags (answer %.1f, event %.1f)' %
          (med, len(rows), statistics.median(r[2] for r in rows),
           statistics.median(r[3] for r in rows)))
    return 0


if __name__ == '__main__':
    a = sys.argv[1:]
    k = a.index('--')
    sys.exit(main(int(a[0]), a[1], a[k + 1:]))
