// BlobsSpyPlugin - lcm-spy plugin: a blobs_t channel as boxes, centroids and ids
// (BlobsView).
package physarum.spy;

import java.awt.event.ActionEvent;
import javax.swing.AbstractAction;
import javax.swing.Action;
import javax.swing.JDesktopPane;
import lcm.spy.ChannelData;
import lcm.spy.SpyPlugin;
import physarum.blobs_t;

public class BlobsSpyPlugin implements SpyPlugin {
    @Override public boolean canHandle(long fingerprint) {
        return fingerprint == blobs_t.LCM_FINGERPRINT;
    }

    @Override public Action getAction(JDesktopPane desk, ChannelData cd) {
        return new AbstractAction("Blobs drawing") {
            private static final long serialVersionUID = 1L;
            @Override public void actionPerformed(ActionEvent e) {
                LiveView.open(desk, cd, "Blobs", (o, size) -> {
                    blobs_t b = (blobs_t)o;
                    String why = BlobsView.untrusted(b);
                    if (why != null)
                        return LiveView.notice("ignored " + why + ": not the daemon's");
                    int cells = BlobsView.extent(b);
                    int zoom = Math.max(1, Math.min(size.width, size.height - BlobsView.CAPTION) / cells);
                    return BlobsView.render(b, cells, zoom);
                });
            }
        };
    }
}
