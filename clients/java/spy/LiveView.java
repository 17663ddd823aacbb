// LiveView - the Swing side of the plugins: an internal frame on lcm-spy's desktop that
// redraws the channel's latest message. lcm-spy stores every decoded message in
// ChannelData.last, so polling it sees what spy sees, on whatever LCM URL spy was given,
// without a second subscription.
package physarum.spy;

import java.awt.Dimension;
import java.awt.Graphics;
import java.awt.image.BufferedImage;
import java.util.function.BiFunction;
import javax.swing.JDesktopPane;
import javax.swing.JInternalFrame;
import javax.swing.JPanel;
import javax.swing.Timer;
import lcm.spy.ChannelData;

final class LiveView extends JPanel {
    private static final long serialVersionUID = 1L;
    /** Redraws at most 10 times a second: frames come at frame_hz, a few a second. */
    private static final int POLL_MS = 100;

    private final ChannelData cd;
    private final BiFunction<Object, Dimension, BufferedImage> draw;
    private Object shown;
    private Dimension shownSize;
    private BufferedImage img;

    private LiveView(ChannelData cd, BiFunction<Object, Dimension, BufferedImage> draw) {
        this.cd = cd;
        this.draw = draw;
        setPreferredSize(new Dimension(480, 520));
    }

    /** open adds a view of cd's channel, drawn by draw(message, panel size), to desk. */
    static void open(JDesktopPane desk, ChannelData cd, String title,
                     BiFunction<Object, Dimension, BufferedImage> draw) {
        LiveView v = new LiveView(cd, draw);
        JInternalFrame jf = new JInternalFrame(title + ": " + cd.name, true, true, true, true);
        jf.setContentPane(v);
        jf.pack();
        jf.setVisible(true);
        desk.add(jf);
        Timer t = new Timer(POLL_MS, e -> v.refresh());
        t.start();
        jf.addInternalFrameListener(new javax.swing.event.InternalFrameAdapter() {
            @Override public void internalFrameClosed(javax.swing.event.InternalFrameEvent e) {
                t.stop();
            }
        });
    }

    /** notice is a one-line image in place of a message the view will not draw. */
    static BufferedImage notice(String text) {
        BufferedImage img = new BufferedImage(480, 30, BufferedImage.TYPE_INT_RGB);
        java.awt.Graphics2D g = img.createGraphics();
        g.setColor(java.awt.Color.WHITE);
        g.fillRect(0, 0, img.getWidth(), img.getHeight());
        g.setColor(java.awt.Color.BLACK);
        g.drawString(text, 10, 20);
        g.dispose();
        return img;
    }

    /** Redraws when a new message arrived or the panel was resized. */
    private void refresh() {
        Object o = cd.last;
        if (o == null || (o == shown && getSize().equals(shownSize)))
            return;
        shown = o;
        shownSize = getSize();
        img = draw.apply(o, shownSize);
        repaint();
    }

    @Override protected void paintComponent(Graphics g) {
        super.paintComponent(g);
        if (img != null)
            g.drawImage(img, 0, 0, null);
        else
            g.drawString("waiting for " + cd.name, 10, 20);
    }
}
