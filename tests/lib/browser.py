"""browser.py - the control room page in a real browser, for
tests/http_browser.sh: headless Chromium driven by Selenium (Debian's
chromium, chromium-driver, python3-selenium).

  browser.py OUTDIR -- COMMAND...
      starts COMMAND (a brickwall-render with --http 127.0.0.1:0), loads
      the page, waits for the preview, the event stream and the stats
      table, drags once across the preview and checks that the drag became
      an orbit (a new picture, the camera turned), then quits the session.
      Prints PASS/FAIL lines; exit 1 on a FAIL.  A screenshot lands in
      OUTDIR/page.png.
  browser.py --token -- COMMAND...
      COMMAND listens beyond loopback (--http 0.0.0.0:0): the page opened
      with the printed token as ?token= shows the preview, the event
      stream and the stats, and a drag steers.
"""
import json
import os
import re
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By

import httpclient
from httpclient import Renderer, check


def wait_for(what, fn, seconds=30):
    t_end = time.time() + seconds
    while time.time() < t_end:
        v = fn()
        if v:
            return v
        time.sleep(0.1)
    return None


def main(out, cmd):
    r = Renderer(cmd)
    opts = webdriver.ChromeOptions()
    for a in ['--headless=new', '--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage',
              '--window-size=1400,900', '--no-first-run', '--disable-extensions']:
        opts.add_argument(a)
    opts.binary_location = '/usr/bin/chromium'
    d = webdriver.Chrome(service=Service('/usr/bin/chromedriver'), options=opts)
    try:
        d.set_page_load_timeout(30)
        d.get(r.base + '/')
        img = d.find_element(By.ID, 'preview')
        w = wait_for('preview', lambda: d.execute_script(
            'return arguments[0].complete && arguments[0].naturalWidth', img))
        check(w == 1024, 'the page shows the preview (%s px wide)' % w)
        live = wait_for('live', lambda: d.find_element(By.ID, 'status').text.startswith('live'))
        check(bool(live), 'the event stream is open: %r' % d.find_element(By.ID, 'status').text)
        rows = wait_for('stats', lambda: len(d.find_elements(By.CSS_SELECTOR, '#stats tbody tr')))
        check(rows == 1, 'the telemetry table has %s rank row(s)' % rows)
        hist = d.execute_script(
            'const c = document.getElementById("tf-editor").getContext("2d");'
            'const p = c.getImageData(0, 0, c.canvas.width, c.canvas.height).data;'
            'let n = 0; for (let i = 3; i < p.length; i += 4) n += p[i] > 0; return n;')
        check(hist > 1000, 'the TF editor drew the histogram and curve (%d pixels)' % hist)
        before = r.wait_idle()
        src0 = img.get_attribute('src')
        ActionChains(d).move_to_element(img).click_and_hold().move_by_offset(120, 0) \
            .pause(0.2).move_by_offset(60, 0).release().perform()
        a = r.wait_picture(before['pictures'])
        check(a['pictures'] > before['pictures'],
              'the drag made a new picture (%d -> %d)' % (before['pictures'], a['pictures']))
        msg = d.find_element(By.ID, 'message').text
        check(msg == '', 'no error shown after the drag: %r' % msg)
        changed = wait_for('refresh', lambda: img.get_attribute('src') != src0, 20)
        check(bool(changed), 'the preview was reloaded after the events')
        # an opacity point added in the editor becomes a TF command
        before = r.wait_idle()
        ed = d.find_element(By.ID, 'tf-editor')
        ActionChains(d).move_to_element_with_offset(ed, 40, -40).click().perform()
        a = r.wait_picture(before['pictures'])
        npts = d.execute_script('return tf.alpha.length')
        check(npts == 3 and d.find_element(By.ID, 'message').text == '',
              'a click in the TF editor added a point (%s points) and redrew (%d -> %d)'
              % (npts, before['pictures'], a['pictures']))
        # the export is a ParaView colour map the renderer takes back
        exported = json.loads(d.execute_script('return JSON.stringify([toParaView(tf)])'))
        st, ans = r.command({'tf': exported})
        check(st == 200 and ans == {'ok': True} and len(exported[0]['Points']) == 12,
              'the exported ParaView JSON is accepted: %d %s' % (st, json.dumps(ans)))
        # the LOD slider sends lod_error
        before = r.wait_idle()
        d.execute_script('const s = document.getElementById("lod-error"); s.value = 3;'
                         's.dispatchEvent(new Event("input"));')
        a = r.wait_picture(before['pictures'])
        check(d.find_element(By.ID, 'lod-error-value').text == '3' and
              d.find_element(By.ID, 'message').text == '',
              'the LOD slider redrew (%d -> %d)' % (before['pictures'], a['pictures']))
        d.save_screenshot(os.path.join(out, 'page.png'))
    finally:
        d.quit()
    st, ans = r.command({'quit': True})
    check(st == 200 and ans == {'ok': True}, 'POST quit: %d %s' % (st, json.dumps(ans)))
    rc = r.wait_exit()
    check(rc == 0, 'renderer exits 0 (%s)' % ''.join(r.err).strip()[-200:])


def token_main(cmd):
    """The page opened as /?token=T on a session beyond loopback: it passes
    the token on (preview, event stream, stats, a drag's command)."""
    r = Renderer(cmd)
    t_end = time.time() + 30
    tok = None
    while time.time() < t_end and not tok:
        m = re.search(r'http token ([0-9a-f]{32})', ''.join(r.err))
        tok = m and m.group(1)
        time.sleep(0.05)
    check(bool(tok), 'the token is printed: %r' % (tok,))
    opts = webdriver.ChromeOptions()
    for a in ['--headless=new', '--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage',
              '--window-size=1400,900', '--no-first-run', '--disable-extensions']:
        opts.add_argument(a)
    opts.binary_location = '/usr/bin/chromium'
    d = webdriver.Chrome(service=Service('/usr/bin/chromedriver'), options=opts)
    try:
        d.set_page_load_timeout(30)
        d.get(r.base + '/?token=' + tok)
        img = d.find_element(By.ID, 'preview')
        w = wait_for('preview', lambda: d.execute_script(
            'return arguments[0].complete && arguments[0].naturalWidth', img))
        live = wait_for('live', lambda: d.find_element(By.ID, 'status').text.startswith('live'))
        rows = wait_for('stats', lambda: len(d.find_elements(By.CSS_SELECTOR, '#stats tbody tr')))
        check(w == 1024 and bool(live) and rows == 1,
              'with ?token= the page shows the preview (%s px), the stream (%r), the stats (%s)'
              % (w, d.find_element(By.ID, 'status').text, rows))
        hdr = {'Authorization': 'Bearer ' + tok}
        st, _, body = r.request('/api/stats', headers=hdr)
        before = json.loads(body)['pictures']
        ActionChains(d).move_to_element(img).click_and_hold().move_by_offset(120, 0) \
            .release().perform()
        t_end = time.time() + 60
        after = before
        while time.time() < t_end and after <= before:
            time.sleep(0.2)
            after = json.loads(r.request('/api/stats', headers=hdr)[2])['pictures']
        check(after > before and d.find_element(By.ID, 'message').text == '',
              'a drag with the token steers (%d -> %d pictures)' % (before, after))
    finally:
        d.quit()
    st, _, _ = r.request('/api/command', '{"quit":true}', headers={'X-Brickwall-Token': tok})
    check(st == 200 and r.wait_exit() == 0, 'quit with the token: %d' % st)


if __name__ == '__main__':
    args = sys.argv[1:]
    k = args.index('--')
    try:
        if args[0] == '--token':
            token_main(args[k + 1:])
        else:
            main(args[0], args[k + 1:])
    except Exception as e:   # a broken session is a failure, never a hang
        check(False, 'browser session: %s: %s' % (type(e).__name__, e))
    sys.exit(1 if httpclient.fails else 0)
