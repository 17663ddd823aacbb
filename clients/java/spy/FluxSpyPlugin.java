// FluxSpyPlugin - lcm-spy plugin: a flux_frame_t channel as an image in the paper's style
// (FluxView). lcm-spy finds it on its classpath (clients/physarum-spy) and offers it on the
// channel's right-click menu.
package physarum.spy;

import java.awt.event.ActionEvent;
import javax.swing.AbstractAction;
import javax.swing.Action;
import javax.swing.JDesktopPane;
import lcm.spy.ChannelData;
import lcm.spy.SpyPlugin;
import physarum.flux_frame_t;

public class FluxSpyPlugin implements SpyPlugin {
    @Override public boolean canHandle(long fingerprint) {
        return fingerprint == flux_frame_t.LCM_FINGERPRINT;
    }

    @Override public Action getAction(JDesktopPane desk, ChannelData cd) {
        return new AbstractAction("Flux image") {
            private static final long serialVersionUID = 1L;
            @Override public void actionPerformed(ActionEvent e) {
                LiveView.open(desk, cd, "Flux", (o, size) -> {
                    flux_frame_t f = (flux_frame_t)o;
                    String why = FluxView.untrusted(f);
                    if (why != null)
                        return LiveView.notice("ignored " + why + ": not the daemon's");
                    return FluxView.render(f, FluxView.zoomFor(f, size.width, size.height));
                });
            }
        };
    }
}
