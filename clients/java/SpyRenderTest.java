// SpyRenderTest - headless checks of the lcm-spy plugins' drawing (physarum.spy.FluxView,
// BlobsView) against the frames they draw: constructed frames, and, given an lcm-logger
// file, the last flux frame and blobs message a live daemon sent.
//
// Usage: java -Djava.awt.headless=true -cp lcm.jar:physarum_types.jar:physarum_spy.jar:.
//        SpyRenderTest [LOGFILE PREFIX]
// Prints one line per check; exits 1 if any fails.
import java.awt.image.BufferedImage;
import java.io.IOException;
import lcm.logging.Log;
import physarum.blob_t;
import physarum.blobs_t;
import physarum.flux_frame_t;
import physarum.spy.BlobsView;
import physarum.spy.FluxView;

public class SpyRenderTest {
    static int failures = 0;

    static void check(boolean ok, String what) {
        System.out.println((ok ? "ok   " : "FAIL ") + what);
        if (!ok)
            failures++;
    }

    static int grey(BufferedImage img, int x, int y) {
        return img.getRGB(x, y) & 0xff;
    }

    /** A frame whose pixel value falls with the distance from (mx, my), 255 there. */
    static flux_frame_t peak(int w, int h, int mx, int my) {
        flux_frame_t f = new flux_frame_t();
        f.step = 1234;
        f.width = f.crop_width = w;
        f.height = f.crop_height = h;
        f.downsample = 1;
        f.scale = 2.5;
        f.size = w * h;
        f.data = new byte[f.size];
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++)
                f.data[y * w + x] = (byte)Math.max(0, 255 - 20 * (Math.abs(x - mx) + Math.abs(y - my)));
        return f;
    }

    /** checkFrame: the image's darkest frame pixel is the frame's maximum, and every image
     *  pixel is the inverted frame pixel under it. */
    static void checkFrame(flux_frame_t f, int zoom, String name) {
        BufferedImage img = FluxView.render(f, zoom);
        int best = 256, bx = -1, by = -1, mismatches = 0, argmax = 0;
        for (int i = 1; i < f.size; i++)
            if ((f.data[i] & 0xff) > (f.data[argmax] & 0xff))
                argmax = i;
        for (int y = 0; y < f.height * zoom; y++)
            for (int x = 0; x < f.width * zoom; x++) {
                int v = grey(img, x, y);
                if (v < best) { best = v; bx = x; by = y; }
                mismatches += v != 255 - (f.data[(y / zoom) * f.width + x / zoom] & 0xff) ? 1 : 0;
            }
        check(mismatches == 0, name + ": every pixel is 255 - flux (" + mismatches + " differ)");
        check(bx / zoom == argmax % f.width && by / zoom == argmax / f.width,
              name + ": darkest pixel (" + bx / zoom + "," + by / zoom + ") is the flux max ("
              + argmax % f.width + "," + argmax / f.width + ")");
        int bar = f.height * zoom + FluxView.BAR_TOP + FluxView.BAR_H / 2;
        check(grey(img, FluxView.BAR_MARGIN, bar) > 250
              && grey(img, img.getWidth() - FluxView.BAR_MARGIN - 1, bar) < 5,
              name + ": legend runs white (0) to black (scale)");
    }

    static blob_t blob(int id, double cx, double cy, int x0, int y0, int x1, int y1) {
        blob_t b = new blob_t();
        b.id = id; b.cx = cx; b.cy = cy; b.x0 = x0; b.y0 = y0; b.x1 = x1; b.y1 = y1;
        b.absorbed = new int[0];
        return b;
    }

    /** checkBlobs: the centroid pixel and the box corner of blobs from..nblobs-1 carry their
     *  blob's colour (a blob drawn later may cover an earlier one's where they overlap). */
    static void checkBlobs(blobs_t b, int from, String name) {
        int cells = BlobsView.extent(b), zoom = Math.max(1, 400 / cells);
        BufferedImage img = BlobsView.render(b, cells, zoom);
        for (int i = from; i < b.nblobs; i++) {
            blob_t bl = b.blobs[i];
            int want = BlobsView.colour(bl.id).getRGB() & 0xffffff;
            int c = img.getRGB(BlobsView.px(bl.cx, zoom), BlobsView.px(bl.cy, zoom)) & 0xffffff;
            int k = img.getRGB(bl.x0 * zoom, bl.y0 * zoom) & 0xffffff;
            check(c == want && k == want, String.format("%s: blob %d centroid (%.1f,%.1f) and box"
                  + " corner drawn in its colour (%06x, %06x, want %06x)", name, bl.id, bl.cx, bl.cy, c, k, want));
        }
    }

    static void constructed() {
        checkFrame(peak(40, 25, 31, 7), 3, "constructed 40x25 frame");
        checkFrame(peak(7, 5, 0, 4), 1, "constructed 7x5 frame, max in a corner");
        blobs_t b = new blobs_t();
        b.step = 500;
        b.nblobs = 2;
        b.blobs = new blob_t[] {blob(3, 40.5, 60.2, 30, 50, 52, 71), blob(9, 150.0, 120.7, 141, 110, 160, 131)};
        check(BlobsView.extent(b) == 200, "blobs extent rounds up to 200 cells");
        checkBlobs(b, 0, "constructed blobs");
        untrusted();
    }

    /** Forged messages (anyone on the group can publish) are refused before drawing: a
     *  66-byte frame claiming 30000 x 30000 pixels and a blob box 30000 cells out each
     *  made the views allocate over 3 GB. */
    static void untrusted() {
        flux_frame_t f = peak(7, 5, 0, 4);
        check(FluxView.untrusted(f) == null, "a well-formed frame is trusted");
        f.width = f.height = 30000;
        f.size = 0;
        f.data = new byte[0];
        check(FluxView.untrusted(f) != null, "a 30000 x 30000 frame of no pixels is refused");
        f = peak(7, 5, 0, 4);
        f.size = 34;
        check(FluxView.untrusted(f) != null, "a frame whose size is not width x height is refused");
        blobs_t b = new blobs_t();
        b.nblobs = 1;
        b.blobs = new blob_t[] {blob(3, 40.5, 60.2, 30, 50, 52, 71)};
        check(BlobsView.untrusted(b) == null, "well-formed blobs are trusted");
        b.blobs[0].x1 = b.blobs[0].y1 = 30000;
        check(BlobsView.untrusted(b) != null, "a blob box 30000 cells out is refused");
        b.blobs = new blob_t[] {blob(3, Double.NaN, 60.2, 30, 50, 52, 71)};
        check(BlobsView.untrusted(b) != null, "a NaN centroid is refused");
    }

    /** The last FLUX and BLOBS messages of a recorded run. */
    static void recorded(String path, String prefix) throws IOException {
        Log log = new Log(path, "r");
        flux_frame_t f = null;
        blobs_t b = null;
        while (true) {
            Log.Event ev;
            try {
                ev = log.readNext();
            } catch (java.io.EOFException end) {
                break;
            }
            if (ev.channel.equals(prefix + "FLUX"))
                f = new flux_frame_t(ev.data);
            else if (ev.channel.equals(prefix + "BLOBS"))
                b = new blobs_t(ev.data);
        }
        check(f != null && b != null, "the log holds a flux frame and a blobs message");
        if (f != null)
            checkFrame(f, 2, "recorded frame, step " + f.step);
        if (b != null && b.nblobs > 0)
            checkBlobs(b, b.nblobs - 1, "recorded blobs, step " + b.step);
    }

    static void layout(java.awt.Container c) {
        c.doLayout();
        for (java.awt.Component k : c.getComponents())
            if (k instanceof java.awt.Container)
                layout((java.awt.Container)k);
    }

    /** The plugins as lcm-spy drives them: getAction on a desktop, the channel's last message
     *  set, then the desktop painted to an image: the flux view's darkest pixel is black. */
    static void plugins() throws Exception {
        javax.swing.JDesktopPane desk = new javax.swing.JDesktopPane();
        desk.setSize(700, 700);
        lcm.spy.ChannelData cd = new lcm.spy.ChannelData();
        cd.name = "PHYSARUM_FLUX";
        cd.last = peak(60, 40, 12, 30);
        physarum.spy.FluxSpyPlugin fp = new physarum.spy.FluxSpyPlugin();
        check(fp.canHandle(flux_frame_t.LCM_FINGERPRINT) && !fp.canHandle(blobs_t.LCM_FINGERPRINT)
              && new physarum.spy.BlobsSpyPlugin().canHandle(blobs_t.LCM_FINGERPRINT),
              "each plugin claims its own type's fingerprint only");
        javax.swing.SwingUtilities.invokeAndWait(() -> {
            fp.getAction(desk, cd).actionPerformed(null);
            layout(desk); // no window, so no layout pass happens on its own
        });
        Thread.sleep(600); // the view polls cd.last every 100 ms
        BufferedImage shot = new BufferedImage(700, 700, BufferedImage.TYPE_INT_RGB);
        javax.swing.SwingUtilities.invokeAndWait(() -> desk.paint(shot.getGraphics()));
        int blacks = 0;
        for (int y = 0; y < 700; y++)
            for (int x = 0; x < 700; x++)
                blacks += (shot.getRGB(x, y) & 0xffffff) == 0 ? 1 : 0;
        check(desk.getAllFrames().length == 1 && blacks > 0,
              "Flux image action opens a view that draws the frame (" + blacks + " black pixels)");
        if (System.getenv("SPY_SHOT") != null)
            javax.imageio.ImageIO.write(shot, "png", new java.io.File(System.getenv("SPY_SHOT")));
    }

    public static void main(String[] args) throws Exception {
        if (args.length == 1 && args[0].equals("--plugins"))
            plugins();
        else if (args.length == 2)
            recorded(args[0], args[1]);
        else
            constructed();
        System.exit(failures == 0 ? 0 : 1);
    }
}
