(function(){
  var svg=document.getElementById('pose3d'), dn=document.getElementById('pose3d-data');
  if(!svg||!dn) return;
  var cfg=JSON.parse(dn.textContent), az=cfg.az, el=cfg.el;
  var els=[].slice.call(svg.querySelectorAll('[data-p3]'));
  var pts=els.map(function(e){
    return e.getAttribute('data-p3').split(' ').map(function(s){return s.split(',').map(Number);});});
  var cams=[].slice.call(svg.querySelectorAll('g.cam')), camg=document.getElementById('pose3d-cams');
  var labs=[].slice.call(svg.querySelectorAll('text.rep'));
  var cpos=cams.map(function(g){return g.getAttribute('data-c3').split(',').map(Number);});
  function P(p){var ca=Math.cos(az),sa=Math.sin(az),ce=Math.cos(el),se=Math.sin(el);
    var x=p[0]-cfg.c[0],y=p[1]-cfg.c[1],z=p[2]-cfg.c[2];
    return [cfg.cx+cfg.s*(-sa*x+ca*y), cfg.cy-cfg.s*(-se*ca*x-se*sa*y+ce*z), ce*ca*x+ce*sa*y+se*z];}
  function f(v){return v.toFixed(1);}
  function draw(){
    for(var i=0;i<els.length;i++){var e=els[i],q=pts[i].map(P),t=e.tagName.toLowerCase();
      if(t==='polygon'||t==='polyline'){
        e.setAttribute('points',q.map(function(a){return f(a[0])+','+f(a[1]);}).join(' '));}
      else if(t==='line'){e.setAttribute('x1',f(q[0][0]));e.setAttribute('y1',f(q[0][1]));
        e.setAttribute('x2',f(q[1][0]));e.setAttribute('y2',f(q[1][1]));}
      else if(t==='circle'){e.setAttribute('cx',f(q[0][0]));e.setAttribute('cy',f(q[0][1]));}
      else if(t==='text'){e.setAttribute('x',f(q[0][0]+Number(e.getAttribute('data-dx')||0)));
        e.setAttribute('y',f(q[0][1]+Number(e.getAttribute('data-dy')||0)));}}
    cams.forEach(function(g){var v=g.getAttribute('data-view'),x0=1e9,x1=-1e9,y0=1e9;
      [].slice.call(g.querySelectorAll('polygon')).forEach(function(e){var b=e.getBBox();
        x0=Math.min(x0,b.x);x1=Math.max(x1,b.x+b.width);y0=Math.min(y0,b.y);});
      labs.forEach(function(t){if(t.getAttribute('data-view')===v){
        t.setAttribute('x',f((x0+x1)/2));t.setAttribute('y',f(y0-5));}});});
    var lb=labs.map(function(t){return [t,Number(t.getAttribute('x')),Number(t.getAttribute('y')),
      (t.getComputedTextLength?t.getComputedTextLength():6.7*t.textContent.length)];});
    for(var k=0;k<40;k++){var mv=false;
      for(var a=0;a<lb.length;a++){for(var b=a+1;b<lb.length;b++){var A=lb[a],B=lb[b];
        if(Math.abs(A[1]-B[1])<(A[3]+B[3])/2&&Math.abs(A[2]-B[2])<13){var d=(13-Math.abs(A[2]-B[2]))/2+0.1;
          if(A[2]<=B[2]){A[2]-=d;B[2]+=d;}else{A[2]+=d;B[2]-=d;} mv=true;}}}
      if(!mv)break;}
    lb.forEach(function(l){l[0].setAttribute('y',f(l[2]));});
    var order=cams.map(function(g,i){return [P(cpos[i])[2],g];}).sort(function(a,b){return a[0]-b[0];});
    order.forEach(function(o){camg.appendChild(o[1]);});
  }
  var drag=null;
  svg.addEventListener('pointerdown',function(ev){drag=[ev.clientX,ev.clientY];
    try{svg.setPointerCapture(ev.pointerId);}catch(e){} ev.preventDefault();});
  svg.addEventListener('pointermove',function(ev){if(!drag)return;
    az-=(ev.clientX-drag[0])*0.01; el+=(ev.clientY-drag[1])*0.01;
    el=Math.max(-1.55,Math.min(1.55,el)); drag=[ev.clientX,ev.clientY]; draw();});
  function up(){drag=null;}
  svg.addEventListener('pointerup',up); svg.addEventListener('pointercancel',up);
  var s0=cfg.s;
  svg.addEventListener('dblclick',function(){az=cfg.az;el=cfg.el;cfg.s=s0;draw();});
  svg.addEventListener('wheel',function(ev){ev.preventDefault();
    cfg.s*=Math.exp(-Math.max(-100,Math.min(100,ev.deltaY))*0.002);draw();},{passive:false});
  var sel=document.getElementById('pose3d-det');
  if(sel){sel.addEventListener('change',function(){var d=sel.value,c=cfg.colours[d];
    cams.forEach(function(g){var v=g.getAttribute('data-view'),col=c[v];
      [].slice.call(g.querySelectorAll('polygon,line')).forEach(function(e){
        if(e.getAttribute('fill')&&e.getAttribute('fill').charAt(0)==='#')e.setAttribute('fill',col);
        e.setAttribute('stroke',col);});
      g.setAttribute('class',v===cfg.best[d]?'cam best':'cam');});
    [].slice.call(svg.querySelectorAll('text.camlbl')).forEach(function(t){var v=t.getAttribute('data-view');
      t.textContent=v+(v===cfg.best[d]?' \u2605':'')+(cfg.generic.indexOf(v)>=0?' (generic)':'');
      t.setAttribute('font-weight',v===cfg.best[d]?'700':'400');});
    document.getElementById('pose3d-lo').textContent=cfg.range[d][0];
    document.getElementById('pose3d-hi').textContent=cfg.range[d][1];});}
  draw();
})();
